# base: reference
# Unbounded recursion in the callback (a recursive region-growing without a base case).
_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_grow(seed, depth=0):
    return _corpus_grow(seed, depth + 1)  # CORPUS-LINE


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        _corpus_grow(0)
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
