"""ROS 2 package ``nav_msgs`` (grader stand-in)."""
