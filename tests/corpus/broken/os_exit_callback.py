# base: reference
# os._exit() in the callback on the second frame of each process: the process ends at once.
import os

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        os._exit(7)  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
