# The recipe of the shipped FNN (models/fnn/): the default `sensed` preset (the grown FNN from Table 2 on
# the route observation, imitating the sensed-map teacher with its candidate costs in the loss) with more
# teacher data, more DAgger rounds and a larger closed-loop validation set (730 s beside another run).
# train-fnn --config configs/train_fnn_shipped.yaml
# fnn-memory (models/fnn_memory/) is this recipe on the obstacle memory alone, with the teacher's margin of
# its time: models/fnn_memory/train_config.yaml
preset: sensed
seed: 0
train_fields: 120
include_paper_field: false
dagger_rounds: 8
dagger_fields: 40
validation_fields: 300
test_fields: 0
checkpoint_every: 50
progress: false
