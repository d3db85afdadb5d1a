# Parameters of `m4bt ros executive` (node m4bt_executive): overrides of the mission's configuration.
#   m4bt ros executive --mission MISSION.yaml --ros-args --params-file ros/params/m4bt_executive.yaml
# Every name is an m4bt config field (m4bt/config.py); any section may appear here.
m4bt_executive:
  ros__parameters:
    ros:
      executive_perception: remote    # /m4bt/costmap from `m4bt ros perception` (the GPU laptop)
      executive_controller: builtin
    executive:
      tick_rate_hz: 10.0
    flight:                           # the flights the mode selector prices (modes.count_climb)
      clearance_m: 1.0                # PLACEHOLDER: as m4bt_flight.yaml
      vertical_speed_mps: 0.5         # PLACEHOLDER: the autopilot's climb and descent speed
