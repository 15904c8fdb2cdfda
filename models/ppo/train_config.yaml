total_timesteps: 3000000
n_envs: 8
vec_env: dummy
normalize_observations: true
observation: standard
env:
  scenario: random
  reward:
    progress: 2.0
    progress_metric: geodesic
    goal: 10.0
    collision: -10.0
    step: -0.01
    clearance: -2.0
    clearance_threshold_m: 0.1
policy_layers:
- 128
- 128
learning_rate: 0.0003
learning_rate_final: 3.0e-05
ent_coef: 0.01
ent_coef_final: 0.0
n_steps: 256
batch_size: 1024
n_epochs: 10
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
vf_coef: 0.5
max_grad_norm: 0.5
eval_every_steps: 150000
eval_episodes: 50
checkpoint_every_steps: 150000
seed: 0
tensorboard: false
progress_bar: false
