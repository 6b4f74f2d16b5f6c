"""ROS 2 package ``shape_msgs`` (grader stand-in)."""
