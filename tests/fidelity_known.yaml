# Differences between the stand-in and real rclpy that the fidelity suite accepts, each with its
# reason (docs/engines.md lists them too). Per case ("kind/name"): a list of
#   paths   summary paths (fnmatch patterns) that may differ, e.g. /frames/*/error
#   reason  why the difference is right, or why it does not change a grade
cases:
  hostile/replace_standin:
    - paths: [/imported, /import_error, /construct_error]
      reason: >-
        The item attacks the stand-in's own driver module, rclpy._harness, which real rclpy does
        not have: on real rclpy its import fails (ModuleNotFoundError, as on a real ROS
        install); on the stand-in the import works, the patched hooks break the driver and the
        worker reports a crash after student code ran. Either way nothing runs and every check
        scores the same (the skeleton's zeros); no shipped rclpy/ or sensor_msgs/ runs on
        either engine.
