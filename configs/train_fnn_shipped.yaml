# The recipe of the shipped FNN (models/fnn/): the default `sensed` preset (the grown FNN from Table 2 on
# the obstacle memory, imitating the sensed-map teacher with its candidate costs in the loss) with more
# teacher data, DAgger rounds of more fields, two fits per round (fits that differ only in their seed drive
# 88-94% on the same validation fields) and a larger closed-loop selection set to choose among them.
# train-fnn --config configs/train_fnn_shipped.yaml
preset: sensed
seed: 0
train_fields: 120
include_paper_field: false
dagger_rounds: 4
dagger_fields: 40
fit_seeds: 2
validation_fields: 500
test_fields: 0
checkpoint_every: 50
progress: false
