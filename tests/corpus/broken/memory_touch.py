# base: reference
# A memory blow-up that grows slowly: a list of 1 MB blocks appended until memory runs out.
_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        keep = []
        while True:
            keep.append(bytearray(1 << 20))  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
