# train-fnn preset "anchored" (the default, and TrainFNNConfig's defaults): the behaviour-fusion FNN from its
# written design, expert paths with DART noise plus DAgger rounds, Adam anchored to the design with the
# structural parameters frozen, and the round kept that drives best on the validation fields.
model: behaviour
dart_noise_deg: 10.0
dagger_rounds: 3
fit: {preset: adam, learning_rate: 0.02, epochs: 300, patience: 100, anchor_weight: 0.001}
selection: closed_loop
