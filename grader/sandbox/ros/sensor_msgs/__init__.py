"""ROS 2 package ``sensor_msgs`` (grader stand-in)."""
