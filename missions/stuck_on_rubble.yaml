doc: >
  A field of loose 3 cm rubble fills the corridor. It looks rough but passable (costs below
  the impassable 80), and there is no way round, so the robot drives on; at its edge the
  wheels find no grip (sim.rubble_slip_fraction 1.0: a wheel on a stone turns without moving
  the body), the distance to the goal stops shrinking and the stuck detector fires (STUCK).
  The robot flies the rest of the way to the goal. (The controller's own progress check,
  Nav2's 10 s, would abort a little earlier; it is given 20 s here so that the thesis's
  stuck detector decides.)
tree: ../trees/default.yaml
world:
  size_m: [10.0, 3.0]
  start: {x: 1.0, y: 1.5, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 4}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 9.95, y1: 0.05}
    - {type: wall, x0: 0.05, y0: 2.95, x1: 9.95, y1: 2.95}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 2.95}
    - {type: wall, x0: 9.95, y0: 0.05, x1: 9.95, y1: 2.95}
    - {type: rubble, x: 4.3, y: 1.5, radius_m: 1.3, stone_size_m: 0.03, count: 7000, seed: 1}
    - {type: rubble, x: 5.5, y: 1.5, radius_m: 1.3, stone_size_m: 0.03, count: 7000, seed: 2}
goals:
  - [8.5, 1.5]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
  sim: {rubble_slip_fraction: 1.0, slip_fraction_std: 0.0}
  controller: {progress_timeout_s: 20.0}
time_limit_s: 120
backend: sim
