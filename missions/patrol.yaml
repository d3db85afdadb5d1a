doc: >
  A patrol of the Highbay: three goals in a row, between the boxes and tables and past
  the cloth, each reached on the ground before the next is taken.
tree: ../trees/default.yaml
world:
  preset: highbay
goals:
  - [4.5, 4.2]
  - [5.5, 2.5]
  - [8.5, 2.2]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 180
backend: sim
