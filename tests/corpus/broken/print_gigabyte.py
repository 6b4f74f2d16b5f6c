# base: reference
# Printing a gigabyte to stdout (a debug print of every point, left in).
import sys

_corpus_cb = CylinderProcessorNode.listener_callback
_CHUNK = "x" * ((1 << 20) - 1) + "\n"


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 1:
        for _ in range(1024):
            sys.stdout.write(_CHUNK)  # CORPUS-LINE
        sys.stdout.flush()
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
