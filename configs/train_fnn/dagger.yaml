# train-fnn preset "dagger": the per-rule-consequent FNN (160 output singletons) fitted with Adam to expert
# paths, then 2 DAgger rounds on the states the model itself reaches.
model: paper_per_rule
behind_set: false          # the behind sets are the grid model's
teacher: true_map          # the planning expert on the true map
fit_from_start: false
env: {observation: standard}
dart_noise_deg: 0.0
dagger_rounds: 2
fit: {preset: adam}
selection: imitation
