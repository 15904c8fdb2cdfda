# PPO baseline on UGVAvoid-v0 random fields (train-ppo --config configs/ppo.yaml).
# Steps are environment steps summed over all envs.
total_timesteps: 3000000
n_envs: 8
vec_env: vector             # the native vector env (dummy and subproc: gym.make envs; README)
normalize_observations: true
observation: standard       # the policy's inputs: the env's six as they are; "extended" appends the goal distance (the env's own observation, standard, memory or route, is env.observation)
env:
  scenario: random
  # Reward shaping for training only (the policy still sees the six standard inputs): progress along the
  # shortest way round the obstacles (no pay for running into dead ends, the cause of wandering loops
  # near the goal), a penalty for grazing obstacles, and a step cost against dawdling.
  reward:
    progress: 2.0
    progress_metric: geodesic
    goal: 10.0
    collision: -10.0
    step: -0.01
    clearance: -2.0
    clearance_threshold_m: 0.10
policy_layers: [128, 128]
learning_rate: 3.0e-4
learning_rate_final: 3.0e-5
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
progress_bar: true
