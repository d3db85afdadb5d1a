# Parameters of `m4bt ros drive` (node m4bt_drive): the wheel servos and the transform joints on one bus.
#   m4bt ros drive --ros-args --params-file ros/params/m4bt_drive.yaml
# Every name is an m4bt config field (m4bt/config.py, docs/hardware.md); the ones left out keep
# their default. PLACEHOLDER marks what the thesis does not give: set it for your robot.
m4bt_drive:
  ros__parameters:
    drive:
      port: /dev/ttyUSB0          # U2D2 / USB-RS485 adapter
      baud_rate: 1000000
      motor_ids: [9, 10, 11, 12]  # front-left, front-right, back-left, back-right
    morphology:
      joint_ids: [13, 14, 15, 16]                        # PLACEHOLDER
      ground_angles_deg: [180.0, 180.0, 180.0, 180.0]    # PLACEHOLDER
      aerial_angles_deg: [270.0, 90.0, 270.0, 90.0]      # PLACEHOLDER
      profile_velocity_rpm: 10.0                         # PLACEHOLDER
      transform_timeout_s: 10.0
