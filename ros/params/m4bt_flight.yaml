# Parameters of `m4bt ros flight` (node m4bt_flight): the flight bridge to the MAVLink autopilot.
#   m4bt ros flight --ros-args --params-file ros/params/m4bt_flight.yaml
# Every name is an m4bt config field (m4bt/config.py, FlightConfig; docs/hardware.md, Flight).
# None of these comes from the thesis (it left flight to future work): all are PLACEHOLDERs.
m4bt_flight:
  ros__parameters:
    flight:
      connection: /dev/ttyACM0     # the autopilot's USB/telemetry port; or udpin:127.0.0.1:14550
      baud_rate: 921600
      autopilot_system_id: 1
      guided_mode: 4               # ArduCopter GUIDED
      land_mode: 9                 # ArduCopter LAND
      clearance_m: 1.0             # also in m4bt_executive.yaml, where the mode selector prices flights
      local_origin_x_m: 0.0        # map-frame position of the autopilot's local NED origin
      local_origin_y_m: 0.0
      local_north_yaw_rad: 1.5707963267948966
      geofence_radius_m: 30.0
      low_battery_percent: 20.0
