doc: >
  Generated world 14 of the missions bench (10 m x 5 m, four boxes, rubble, two cloths, a plank),
  kept as a mission. East of the start the robot reaches a channel between a cloth and the
  boxes, with two narrow ways on to the goal: north along the wall, and south out of the
  channel's foot. Seen from the channel, each way looks closed from beside it and open from
  farther off. The costmap keeps the nearer view of every cell, so the robot does not turn
  back to a way it has seen closed from close by: it leaves the channel the way it came and
  drives round by the south wall (20.5 m, 3,442 J). With the last view winning, it turned back
  and forth between the two until Stuck fired, and flew (7,521 J).
tree: ../trees/default.yaml
world:
  size_m: [10.0, 5.0]
  start: {x: 1.0, y: 2.5, yaw_rad: 0.0}
  features:
    - {type: wall, x0: 0.05, y0: 0.05, x1: 9.95, y1: 0.05}
    - {type: wall, x0: 0.05, y0: 4.95, x1: 9.95, y1: 4.95}
    - {type: wall, x0: 0.05, y0: 0.05, x1: 0.05, y1: 4.95}
    - {type: wall, x0: 9.95, y0: 0.05, x1: 9.95, y1: 4.95}
    - {type: cloth, x: 4.58, y: 2.8, length_m: 1.29, width_m: 2.45, yaw_rad: 0.113, seed: 392565373}
  generate:
    seed: 14
    boxes: 4
    cloths: 1
    rubble: 1
    ramps: 0
    planks: 1
    steps: 0
    keep_clear: [[1.0, 2.5], [2.2, 2.5], [9.0, 3.16], [4.58, 2.8]]
    keep_clear_radius_m: 1.0
goals:
  - [9.0, 3.16]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 150
backend: sim
