"""ROS 2 Humble ``sensor_msgs_py`` stand-in."""
