# train-fnn default: the behaviour-fusion FNN, anchored imitation + DAgger, closed-loop selection.
# `--set preset=paper` runs the paper's procedure on its 26-parameter FNN instead (see ugv_avoid/train_fnn.py).
preset: anchored
seed: 0
env: {}                  # UGVAvoid-v0 settings (EnvConfig keys); scenario: random (default), a layout file, a folder or a list
train_fields: 40         # expert-rollout fields (seeds.TRAIN)
include_paper_field: false
dagger_fields: 20        # fields per DAgger round (next seeds of TRAIN)
validation_fields: 30    # closed-loop selection (seeds.VALIDATION)
test_fields: 30          # short held-out evaluation (seeds.TEST)
checkpoint_every: 50     # epochs between resumable fit checkpoints
progress: true
