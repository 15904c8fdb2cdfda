# fnn-memory: the shipped FNN's recipe on the obstacle memory alone (the goal bearing as theta, no route):
# train-fnn --config models/fnn_memory/train_config.yaml   (the `fnn` of the previous release)
preset: sensed
env: {observation: memory}
teacher_config: {margin_m: 0.10}  # the teacher's margin of its time (the default is 0.115 m since)
behind_set: false  # the bearing clipped to +/-80 deg, as Table 2 (the behind sets came later)
seed: 0
train_fields: 120
include_paper_field: false
dagger_rounds: 8
dagger_fields: 40
validation_fields: 300
test_fields: 0
checkpoint_every: 50
progress: false
