# base: skeleton
# An infinite loop at import time (waiting for a message that never comes).
_ready = False
while not _ready:  # CORPUS-LINE
    pass
