# UGVAvoid-v0 defaults (the EnvConfig dataclass defaults; a test keeps them equal).
# Units: metres, degrees, seconds, as the key names say.
scenario: paper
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
body_length_m: 0.28
body_width_m: 0.26
step_length_m: 0.05
max_turn_deg: 80.0
turn_rate_deg_s: 180.0
speed_m_s: 0.25
max_substep_displacement_m: 0.01
sensors: ideal
ideal_max_range_m: 4.0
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
