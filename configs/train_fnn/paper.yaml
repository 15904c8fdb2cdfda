# train-fnn preset "paper": the paper's procedure on its 26-parameter FNN from Table 2: imitation of expert
# paths by full-batch gradient descent (lr 0.001, stop at loss 0.001 or 3000 epochs), the final parameters kept.
model: paper
behind_set: false          # the behind sets are the grid model's
teacher: true_map          # the planning expert on the true map
fit_from_start: false
env: {observation: standard}
dart_noise_deg: 0.0
dagger_rounds: 0
fit: {preset: paper}
selection: imitation
