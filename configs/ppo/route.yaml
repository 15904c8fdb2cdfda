# The frame-stacked MLP PPO of configs/ppo/memory_safety.yaml on the route observation (env observation
# "route": d1..d5 from the obstacle memory and theta the bearing of the route over the robot's own sensed
# map, the inputs the shipped fnn reads), 20M steps, updates on one torch thread (a run repeats bit for bit
# with the same thread count). The shipped ppo (models/ppo/) is this run's final/ model, which drove the
# validation fields better than its best/ (README "PPO results").
total_timesteps: 20000000
n_envs: 256
train_fields: 4096
vec_env: vector
vec_env_workers: 2   # the robots stepped in this process and one worker, at once: the same run bit for bit, faster on two cores
normalize_observations: true
observation: standard   # the policy's inputs: the env's observation as it is; "extended" appends the goal distance (the env's own observation is env.observation)
policy: mlp
frame_stack: 4
env:
  scenario: random
  observation: route
  reward:
    progress: 2.0
    progress_metric: geodesic
    goal: 10.0
    collision: -25.0
    step: -0.01
    clearance: -5.0
    clearance_threshold_m: 0.10
    smoothness: -0.05
    steering: -0.1
policy_layers: [128, 128]
learning_rate: 3.0e-4
learning_rate_final: 3.0e-5
ent_coef: 0.005
ent_coef_final: 0.0
n_steps: 64
batch_size: 4096
n_epochs: 5
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
vf_coef: 0.5
max_grad_norm: 0.5
eval_every_steps: 1000000
eval_episodes: 100
checkpoint_every_steps: 1000000
seed: 0
tensorboard: false
progress_bar: false
torch_threads: 1   # 2 trains at ~10.5k steps/s here (README "PPO results"), but torch then rounds differently: the shipped model is the 1-thread run
