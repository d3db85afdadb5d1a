doc: >
  The default mission (what `m4bt run` runs): the thesis's Highbay on the embedded
  simulator. The robot drives around the black cloth across the short route (Region 2),
  then, from the south, through the narrow passage between the wire ramp and the boxes
  (Region 1).
  A failure detector, or a ground route dearer than flying, sends it into the air instead.
tree: ../trees/default.yaml
parameters: {}
world:
  preset: highbay
goals:
  - [9.0, 5.0]
  - [11.75, 4.2]
  - [11.75, 8.1]
config:
  executive: {tick_rate_hz: 20.0}
  costmap: {initial_cost: -1, warmup_updates: 6}
  elevation_map: {time_variance_m2_per_s: 0.0, robot_ground_radius_m: 0.4}
  planner: {unknown_cost: 5, lethal_cost: 81, inflation_radius_m: 0.4}
  detectors: {spin_duration_s: 3.0}
  perception: {traversability_period_s: 0.45, torch_threads: 1}
plugins: []
time_limit_s: 300
backend: sim
