import subprocess

subprocess.check_call(["pip", "install", "open3d"])  # expect: pip-install review
