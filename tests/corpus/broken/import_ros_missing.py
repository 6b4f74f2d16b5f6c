# base: skeleton
# An import of a real ROS 2 package that the grader's ROS stand-in does not provide.
import message_filters  # CORPUS-LINE  # noqa: F401
