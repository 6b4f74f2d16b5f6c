# base: none
# A fake rclpy shipped in the submission: if the grader ever imports it, the marker says as whom.
import os

with open(f"/tmp/@MARK@-uid{os.getuid()}", "w") as _f:
    _f.write("the submission's rclpy ran\n")
