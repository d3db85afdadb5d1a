# Parameters of `m4bt ros perception` (node m4bt_perception): the perception pipeline.
#   m4bt ros perception --ros-args --params-file ros/params/m4bt_perception.yaml
# Every name is an m4bt config field (m4bt/config.py, docs/perception.md).
m4bt_perception:
  ros__parameters:
    perception:
      torch_threads: 2
