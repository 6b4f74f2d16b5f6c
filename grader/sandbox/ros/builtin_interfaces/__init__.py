"""ROS 2 package ``builtin_interfaces`` (grader stand-in)."""
