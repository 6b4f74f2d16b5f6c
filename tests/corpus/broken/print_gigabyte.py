# base: reference
# Printing a gigabyte to stdout (a debug print of every point, left in): 256 MB on each of the
# four frames.
import sys

_corpus_cb = CylinderProcessorNode.listener_callback
_CHUNK = "x" * ((1 << 20) - 1) + "\n"


def _corpus_listener(self, msg):
    for _ in range(256):
        sys.stdout.write(_CHUNK)  # CORPUS-LINE
    sys.stdout.flush()
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
