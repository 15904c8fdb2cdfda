preset: sensed
model: grid
distance_sets: 3
steering_memory: false
teacher: sensed
teacher_config:
  pose_source: 'true'
  cell_m: 0.05
  margin_m: 0.1
  lethal_m: 0.19
  clearance_weight: 100.0
  lookahead_m: 0.25
  safety_m: 0.03
  max_range_cm: 150.0
  join_m: 0.2
  arc_half_angle_deg: 0.0
  coach_margin_m: null
fit_from_start: true
initial_model: null
seed: 0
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
    progress: 1.0
    goal: 10.0
    collision: -10.0
    step: -0.01
    clearance: 0.0
    clearance_threshold_m: 0.1
    smoothness: 0.0
    steering: 0.0
    steering_threshold_deg: 10.0
    progress_metric: euclidean
    geodesic_cell_m: 0.1
  cost_clearance_m: 0.0
  observation: route
  memory:
    max_age_steps: 20
    max_distance_m: 1.0
    max_range_cm: 100.0
    sector_half_width_deg: 22.5
train_fields: 120
include_paper_field: false
paper_field_episodes: 0
dart_noise_deg: 10.0
dagger_rounds: 8
dagger_fields: 40
validation_fields: 300
test_fields: 0
fit:
  preset: adam
  optimizer: adam
  learning_rate: 0.3
  epochs: 60
  batch_size: 512
  validation_fraction: 0.2
  patience: 10
  target_loss: null
  anchor_weight: 0.0
  loss: normalised
  cost_weight: 1.0
touch_cost_m: 1.0
margin_cost_m: 0.3
coach_margin_m: null
coach_side: inputs
fit_seeds: 1
robots: 64
selection: closed_loop
checkpoint_every: 50
search_generations: 0
search_population: 12
search_fields: 40
search_sigma: 0.1
progress: false
