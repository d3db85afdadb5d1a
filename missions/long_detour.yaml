doc: >
  The robot starts near the closed end of a long bay, facing it; the goal lies just past
  the end wall. The only ground route runs back along the bay and round it, much of it over
  ground not yet seen. Flying over the end wall looks cheaper by the mode selector's model
  (d * 400 J/m + 600 J, 1,880 J), but the simulator charges the hop with its climb to 1 m above
  the walls and its descent (about 5,000 J, the missions bench oracle's figure), while the true
  detour costs about 2,100 J. The plans through the unseen bay stay below the hop, so the robot
  drives the detour, for less than half the energy of the flight; Stuck never fires while it
  does.
tree: ../trees/default.yaml
world:
  size_m: [12.0, 8.0]
  start: {x: 6.3, y: 4.0, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 5}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 11.95, y1: 0.05, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 7.95, x1: 11.95, y1: 7.95, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 7.95, height_m: 0.3}
    - {type: wall, x0: 11.95, y0: 0.05, x1: 11.95, y1: 7.95, height_m: 0.3}
    - {type: wall, x0: 2.0, y0: 3.0, x1: 8.0, y1: 3.0, height_m: 0.3}
    - {type: wall, x0: 2.0, y0: 5.0, x1: 8.0, y1: 5.0, height_m: 0.3}
    - {type: wall, x0: 8.0, y0: 3.0, x1: 8.0, y1: 5.0, height_m: 0.3}
goals:
  - [9.5, 4.0]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
  traversability: {min_known_fraction: 0.25}  # the bay's inside corners, see doc
time_limit_s: 120
backend: sim
