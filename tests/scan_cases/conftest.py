"""Nothing below this folder is a test: the files are student-like samples for the scanner."""

collect_ignore_glob = ["*.py", "**/*.py"]
