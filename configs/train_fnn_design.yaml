# The recipe of `fnn-design` (models/fnn_design/): the anchored preset on the behaviour design, with more data, a larger
# closed-loop validation set and a closed-loop cross-entropy search after the DAgger rounds.
# train-fnn --config configs/train_fnn_design.yaml
preset: anchored
seed: 0
env: {}
train_fields: 60
include_paper_field: false
dagger_rounds: 2
dagger_fields: 30
validation_fields: 100
test_fields: 50
checkpoint_every: 50
search_generations: 8
search_population: 12
search_fields: 40
search_sigma: 0.1
progress: false
