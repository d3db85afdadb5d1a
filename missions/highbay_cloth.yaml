doc: >
  The thesis's Highbay, Region 2: a black cloth lies across the short route from the start
  (1.5, 5.0) to the goal. The traversability network scores the cloth costly, so the
  energy-aware planner routes around one of its ends instead of across it; the robot
  stays on the ground and no detector fires.
tree: ../trees/default.yaml
world:
  preset: highbay
goals:
  - [9.0, 5.0]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
time_limit_s: 180
backend: sim
