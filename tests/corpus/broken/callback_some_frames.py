# base: reference
# An exception in the callback on some frames only (every second frame).
_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames % 2 == 0:
        raise IndexError("index 3 is out of bounds for axis 0 with size 3")  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
