# The recipe of the shipped FNN (models/fnn/): the default `sensed` preset (the grown FNN from Table 2, its
# bearing sets continued round the circle, on the route observation, imitating the sensed-map teacher with its
# candidate costs in the loss) with more teacher data, more DAgger rounds, thirty paper-field episodes per round
# and a larger closed-loop validation set (255 s alone; it reproduces models/fnn/ bit for bit).
# train-fnn --config configs/train_fnn_shipped.yaml
# Seed 1: of seeds 0 and 1 of this recipe, the one that drove better on seeds.VALIDATION[1000:2000] (README);
# thirty paper-field episodes drove both seeds better than ten, on random fields and on the paper field.
# fnn-memory (models/fnn_memory/) is this recipe's predecessor on the obstacle memory alone, with the settings
# of its time: models/fnn_memory/train_config.yaml
preset: sensed
seed: 1
train_fields: 120
include_paper_field: false
paper_field_episodes: 30
dagger_rounds: 8
dagger_fields: 40
validation_fields: 300
test_fields: 0
checkpoint_every: 50
progress: false
