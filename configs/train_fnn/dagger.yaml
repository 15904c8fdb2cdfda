# train-fnn preset "dagger": the per-rule-consequent FNN (160 output singletons) fitted with Adam to expert
# paths, then 2 DAgger rounds on the states the model itself reaches.
model: paper_per_rule
dart_noise_deg: 0.0
dagger_rounds: 2
fit: {preset: adam}
selection: imitation
