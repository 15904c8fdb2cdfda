# PPO baseline on UGVAvoid-v0 random fields (train-ppo --config configs/ppo.yaml).
# Steps are environment steps summed over all envs.
total_timesteps: 3000000
n_envs: 8
vec_env: dummy              # measured faster than subproc on 2 cores (README)
normalize_observations: true
observation: standard       # the six inputs the fuzzy controllers get
env:
  scenario: random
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
eval_every_steps: 100000
eval_episodes: 50
checkpoint_every_steps: 100000
seed: 0
tensorboard: false
progress_bar: true
