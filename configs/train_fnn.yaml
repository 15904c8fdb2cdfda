# train-fnn default: the grown FNN (3 sets per distance, 9 bearing sets, 2187 per-rule singletons) from Table 2, on the
# route observation (env observation "route": the obstacle memory's d1..d5, theta the bearing of the route over
# the robot's own sensed map), imitating the sensed-map teacher: DART-noised teacher runs,
# then DAgger rounds, each candidate judged closed-loop on validation fields (see ugv_avoid/train_fnn.py).
# `--set preset=paper` runs the paper's procedure on its 26-parameter FNN instead.
preset: sensed
seed: 0
env: {}                  # UGVAvoid-v0 settings (EnvConfig keys); scenario: random (default), a layout file, a folder or a list
train_fields: 30         # teacher-rollout fields (seeds.TRAIN)
include_paper_field: false
dagger_fields: 15        # fields per DAgger round (next seeds of TRAIN)
validation_fields: 30    # closed-loop selection (seeds.VALIDATION)
test_fields: 30          # short held-out evaluation (seeds.TEST; 0: none)
checkpoint_every: 50     # epochs between resumable fit checkpoints
progress: true
