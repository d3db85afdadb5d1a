doc: >
  Open floor with one 0.7 m box half a metre ahead of the robot and to its left, its near face
  0.25 m from the straight line to the goal: the robot's rectangle (0.53 m wide) does not pass it
  on that line. The controller checks the oriented footprint, swerves right round the box and
  drives on; nothing makes it leave the ground.
tree: ../trees/default.yaml
world:
  size_m: [8.0, 4.0]
  start: {x: 1.0, y: 1.8, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 7}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 7.95, y1: 0.05, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 3.95, x1: 7.95, y1: 3.95, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 3.95, height_m: 0.3}
    - {type: wall, x0: 7.95, y0: 0.05, x1: 7.95, y1: 3.95, height_m: 0.3}
    - {type: box, x: 2.2, y: 2.4, length_m: 0.7, width_m: 0.7, height_m: 0.5}
goals:
  - [7.0, 1.8]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 90
backend: sim
