doc: >
  The thesis's Highbay, Region 1: from the south the robot drives north through the 1.1 m
  passage at x = 11.2 .. 12.3 between the wire ramp (its sides are walls) and the stack of
  boxes, the shortest way to the goal; it stays on the ground and touches neither side.
tree: ../trees/default.yaml
world:
  preset: highbay
  start: {x: 11.75, y: 4.2, yaw_rad: 1.5708}
goals:
  - [11.75, 8.1]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 120
backend: sim
