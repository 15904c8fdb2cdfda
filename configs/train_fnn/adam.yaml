# train-fnn preset "adam": the paper's FNN (or model: paper_per_rule) fitted to expert paths with Adam, a
# validation split and early stopping; the best-validation parameters kept.
model: paper
behind_set: false          # the behind sets are the grid model's
teacher: true_map          # the planning expert on the true map
fit_from_start: false
env: {observation: standard}
dart_noise_deg: 0.0
dagger_rounds: 0
fit: {preset: adam}
selection: imitation
