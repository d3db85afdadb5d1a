doc: >
  One mission for both backends (tests/ros/test_ros_same_mission.py): the default tree drives
  2.5 m across an empty floor beside a box, in process on the simulator and over ROS
  (m4bt ros sim, perception and executive). Configured as the ROS system tests' mission: the
  costmap of a perception node, unmapped ground unknown and planned over at no cost.
tree: ../../../trees/default.yaml
parameters: {}
world:
  preset: flat
  start: {x: 2.0, y: 5.0, yaw_rad: 0.0}
  features:
    - {type: box, x: 3.2, y: 5.9, length_m: 0.6, width_m: 0.6, height_m: 0.3}
config:
  ros: {executive_perception: remote}
  costmap: {initial_cost: -1}
  planner: {unknown_cost: 0}
  modes: {impassable_cost: 90}
  perception: {traversability_period_s: 0.5, torch_threads: 1}
goals:
  - [4.5, 5.0]
time_limit_s: 60
backend: sim
