doc: >
  The mode-transition experiment: the robot stands in a short stretch of corridor closed by
  a wall between it and its goal. As soon as its costmap holds the whole stretch (after the
  perception warm-up, the enclosure lies inside the trusted 3 m crop) the planner finds no
  ground path, twice in a row (NO_PATH), so the robot stops, transforms to aerial, flies over
  the wall, lands on the goal and transforms back; ground navigation then confirms the goal.
tree: ../trees/default.yaml
world:
  size_m: [7.0, 2.4]
  start: {x: 0.6, y: 1.2, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 6.95, y1: 0.05, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 2.35, x1: 6.95, y1: 2.35, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 2.35, height_m: 0.3}
    - {type: wall, x0: 6.95, y0: 0.05, x1: 6.95, y1: 2.35, height_m: 0.3}
    - {type: wall, x0: 2.6, y0: 0.05, x1: 2.6, y1: 2.35, thickness_m: 0.2, height_m: 0.3}
goals:
  - [4.5, 1.2]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 120
backend: sim
