# MLP PPO (no memory), smoothness + steering penalties, 256 robots of the native vector env on 4,096 training fields.
total_timesteps: 10000000
n_envs: 256
train_fields: 4096
vec_env: vector
vec_env_workers: 2   # the robots stepped in this process and one worker, at once: the same run bit for bit, faster on two cores
normalize_observations: true
observation: standard   # the policy's inputs: the env's observation as it is; "extended" appends the goal distance (the env's own observation is env.observation)
policy: mlp
frame_stack: 1
env:
  scenario: random
  reward:
    progress: 2.0
    progress_metric: geodesic
    goal: 10.0
    collision: -10.0
    step: -0.01
    clearance: -2.0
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
