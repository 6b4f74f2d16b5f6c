# base: reference
# A memory blow-up: allocating 50 GB in the callback (a voxel grid as a dense array).
import numpy as np

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        grid = np.ones((50 * 1024**3) // 8, dtype=np.float64)  # CORPUS-LINE
        grid[::4096] = 2.0
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
