# train-fnn preset "anchored" (how fnn-design was tuned): the behaviour-fusion FNN from its written design,
# expert paths with DART noise plus DAgger rounds, Adam anchored to the design with the structural parameters
# frozen, and the round kept that drives best on the validation fields.
model: behaviour
behind_set: false          # the behind sets are the grid model's
teacher: true_map          # the planning expert on the true map
fit_from_start: false
env: {observation: standard}
dart_noise_deg: 10.0
dagger_rounds: 3
fit: {preset: adam, learning_rate: 0.02, epochs: 300, patience: 100, anchor_weight: 0.001}
selection: closed_loop
