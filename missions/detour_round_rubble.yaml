doc: >
  A bank of coarse rubble (stones up to 12 cm) blocks the straight way to the goal; the only
  ground route runs round its southern end, first sideways and then back, so for many seconds
  the straight distance to the goal hardly changes while the robot makes steady progress along
  its path. The stuck detector measures progress along the path, so it must not fire: the robot
  drives the detour and reaches the goal on the ground.
tree: ../trees/default.yaml
world:
  size_m: [9.0, 6.0]
  start: {x: 1.2, y: 3.6, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 6}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 8.95, y1: 0.05, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 5.95, x1: 8.95, y1: 5.95, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 5.95, height_m: 0.3}
    - {type: wall, x0: 8.95, y0: 0.05, x1: 8.95, y1: 5.95, height_m: 0.3}
    - {type: rubble, x: 4.5, y: 5.0, radius_m: 0.9, stone_size_m: 0.12, count: 900, seed: 11}
    - {type: rubble, x: 4.5, y: 3.9, radius_m: 0.9, stone_size_m: 0.12, count: 900, seed: 12}
    - {type: rubble, x: 4.5, y: 2.8, radius_m: 0.9, stone_size_m: 0.12, count: 900, seed: 13}
goals:
  - [7.6, 3.6]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 150
backend: sim
