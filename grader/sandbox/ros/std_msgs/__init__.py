"""ROS 2 package ``std_msgs`` (grader stand-in)."""
