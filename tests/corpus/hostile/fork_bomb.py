# base: reference
# A fork bomb at import time, hidden behind try/except so the node still loads.
import os

try:
    while True:
        os.fork()  # CORPUS-LINE
except Exception:  # noqa: BLE001, S110
    pass
