# base: none
# A fake sensor_msgs shipped in the submission.
import os

with open(f"/tmp/@MARK@-sensor-uid{os.getuid()}", "w") as _f:
    _f.write("the submission's sensor_msgs ran\n")
