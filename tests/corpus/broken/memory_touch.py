# base: reference
# A memory blow-up that grows: a list of 64 MB blocks appended until memory runs out (the blocks
# are never written, so the limit, not the machine's RAM, is what stops it, and always at once).
import numpy as np

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        keep = []
        while True:
            keep.append(np.empty(8 << 20))  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
