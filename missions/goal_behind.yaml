doc: >
  The goal lies 4 m behind the robot, which stands still facing away from it. The controller
  turns it round on the spot (its rotation shim) and drives; the turn was commanded, so the spin
  detector does not fire, and the unseen ring of ground round the robot is not judged
  impassable. The robot stays on the ground.
tree: ../trees/default.yaml
world:
  size_m: [8.0, 4.0]
  start: {x: 5.5, y: 2.0, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 8}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 7.95, y1: 0.05, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 3.95, x1: 7.95, y1: 3.95, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 3.95, height_m: 0.3}
    - {type: wall, x0: 7.95, y0: 0.05, x1: 7.95, y1: 3.95, height_m: 0.3}
goals:
  - [1.5, 2.0]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 90
backend: sim
