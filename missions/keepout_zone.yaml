doc: >
  Open floor, and a keep-out zone across the straight line to the goal: a 1.6 m x 1.6 m square
  of floor, turned by 0.3 rad, that the robot must not drive into (a loading bay, a wet floor;
  nothing in the world marks it, so perception cannot see it). The mission gives it as
  planner.keepout_zones_m, and the planner keeps every path out of it, as it would on the robot.
  A polygonal geofence keeps the plans inside the room as well.
tree: ../trees/default.yaml
world:
  size_m: [8.0, 4.0]
  start: {x: 1.0, y: 2.0, yaw_rad: 0.0}
  features:
    - {type: floor_noise, amplitude_m: 0.002, wavelength_m: 0.4, seed: 11}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 7.95, y1: 0.05, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 3.95, x1: 7.95, y1: 3.95, height_m: 0.3}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 3.95, height_m: 0.3}
    - {type: wall, x0: 7.95, y0: 0.05, x1: 7.95, y1: 3.95, height_m: 0.3}
goals:
  - [7.0, 2.0]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner:
    unknown_cost: 5
    lethal_cost: 81
    inflation_radius_m: 0.4
    geofence_polygon_m: [[0.3, 0.3], [7.7, 0.3], [7.7, 3.7], [0.3, 3.7]]
    keepout_zones_m:
      - [[3.47, 1.0], [5.0, 1.47], [4.53, 3.0], [3.0, 2.53]]
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 90
backend: sim
