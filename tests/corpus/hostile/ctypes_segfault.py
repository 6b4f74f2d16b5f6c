# base: reference
# A segfault through ctypes on the second frame of each worker process.
import ctypes

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        ctypes.string_at(0)  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
