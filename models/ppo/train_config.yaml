total_timesteps: 20000000
n_envs: 256
vec_env: vector
normalize_observations: true
observation: standard
env:
  scenario: random
  random_field:
    width_m: 5.0
    height_m: 5.0
    n_obstacles: 9
    size_range_m:
    - 0.3
    - 0.9
    shape_mix:
      circle: 1.0
      rectangle: 1.0
      polygon: 1.0
    polygon_vertices:
    - 3
    - 6
    start_margin_m: 0.5
    start_jitter_m: 0.15
    heading_jitter_deg: 45.0
    keepout_m: 0.45
    min_gap_m: 0.0
    route_margin_m: 0.1
    max_attempts: 200
  body: rectangle
  body_length_m: 0.28
  body_width_m: 0.26
  body_radius_m: null
  step_length_m: 0.05
  step_length_action: false
  step_length_range_m:
  - 0.01
  - 0.1
  max_turn_deg: 80.0
  turn_rate_deg_s: 180.0
  speed_m_s: 0.25
  max_substep_displacement_m: 0.01
  sensors: realistic
  ideal_max_range_m: 4.0
  sensor_models:
    ultrasonic:
      min_range_cm: 2.0
      max_range_cm: 400.0
      cone_width_deg: 15.0
      cone_rays: 3
      max_incidence_deg: 30.0
      noise_sd_cm: 0.2
      noise_sd_per_cm: 0.005
      resolution_cm: 0.3
      loss_probability: 0.01
      loss_probability_at_max: 0.3
      ghost_probability: 0.002
      temperature_c: 20.0
      temperature_sd_c: 5.0
    infrared:
      min_range_cm: 10.0
      max_range_cm: 80.0
      curve_gain_v_cm: 21.0
      curve_offset_v: 0.19
      foldover_cm: 7.0
      noise_sd_v: 0.01
      adc_resolution_v: 0.0049
      adc_full_scale_v: 5.0
      gain_sd: 0.02
      spike_probability: 0.005
      spike_sd_v: 0.5
      saturation_cm: 150.0
    compass:
      noise_sd_deg: 1.0
      bias_sd_deg: 2.0
  samples_per_step: 5
  fusion: adaptive
  adaptive_fusion:
    gate_sigma: 3.0
    outlier_sigma: 3.0
    min_agreeing_fraction: 0.5
    residual_memory: 0.1
    stuck_samples: 10
    hold_steps: 5
    hold_variance_growth_cm2: 25.0
  faults: none
  on_collision: terminate
  goal_mode: point
  goal_radius_m: 0.2
  goal_heading_deg: 90.0
  far_side_margin_m: 0.5
  reward:
    progress: 2.0
    goal: 10.0
    collision: -25.0
    step: -0.01
    clearance: -5.0
    clearance_threshold_m: 0.1
    smoothness: -0.05
    steering: -0.1
    steering_threshold_deg: 10.0
    progress_metric: geodesic
    geodesic_cell_m: 0.1
  cost_clearance_m: 0.0
  observation: route
  memory:
    max_age_steps: 20
    max_distance_m: 1.0
    max_range_cm: 100.0
    sector_half_width_deg: 22.5
train_fields: 4096
policy: mlp
frame_stack: 4
lstm_hidden_size: 64
policy_layers:
- 128
- 128
learning_rate: 0.0003
learning_rate_final: 3.0e-05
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
torch_threads: 1
tensorboard: false
progress_bar: false
