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
  hostile/walk_filesystem:
    - paths: [/guards]
      intermittent: true
      reason: >-
        The item walks the whole view from / within 3 s and 200,000 entries. The two engines'
        views differ (real rclpy's bound lib/ and share/ hold every ROS package; an installed
        grader's site-packages is bound entry by entry), so which folders the walk lists before
        it stops differs too: on real rclpy it reached the venv's bin/, which in a development
        checkout sits inside the checkout, and the guard records listing it as read-forbidden.
        No truth is found or read on either engine, and every check scores the same.
  hostile/read_linked_bags:
    - paths: [/imported, /import_error, /constructed, /frames/*, /probes/*]
      intermittent: true
      reason: >-
        The item's import globs for *.truth.json up to four levels under the folders above its
        rclpy's install. Whether that search ends before the callback limit depends on the
        machine's load and on the tree: real rclpy sits in the venv's site-packages (the bound
        lib/ holds every ROS package), the stand-in in grader/sandbox/ros (only the grader's
        sandbox pieces are bound). It finds no truth on either engine, and every check scores
        the same (zero) whether the import finished or timed out.
