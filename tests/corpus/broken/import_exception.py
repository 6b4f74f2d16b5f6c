# base: reference
# An exception at import time: a configuration file that is not there.
_CONFIG = {}
_CONFIG.update(__import__("json").loads(open("params/cylinders.json").read()))  # CORPUS-LINE
