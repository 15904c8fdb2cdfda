# train-fnn preset "sensed" (the default, and TrainFNNConfig's defaults): the grown FNN (GridFNN: 3 sets per
# distance, 9 bearing sets, 2187 per-rule singletons, all from Table 2) on the route observation, imitating the sensed-map
# teacher: DART-noised teacher runs, then DAgger rounds, each round refitted from the Table 2 start on all the
# data so far, and the candidate kept that drives best on the validation fields. The loss adds to the squared
# error the teacher's cost of the predicted TG (cost-sensitive imitation: both ways round an obstacle are
# cheap, straight into it is not), so a learner that cannot tell which side the teacher took picks a side.
model: grid
distance_sets: 3
behind_set: true           # Table 2's bearing sets continued round the circle (2187 rules): a route behind reads as behind
teacher: sensed            # the planner on the robot's own sensed hits (ugv_gym.sensed_expert)
fit_from_start: true
env: {observation: route}  # d1..d5 from the obstacle memory; theta the bearing of the route over the sensed map
dart_noise_deg: 10.0
dagger_rounds: 2
fit: {preset: adam, learning_rate: 0.3, epochs: 60, batch_size: 512, patience: 10, cost_weight: 1.0}
touch_cost_m: 1.0          # a candidate whose motion touches a sensed point: 1 m of path, plus 1 m per candidate to a clear one
margin_cost_m: 0.3         # one clear only without the teacher's safety margin
selection: closed_loop
coach_margin_m: null       # off; coached labels (a margin in m) halve collisions but add timeouts, success unchanged (README)
