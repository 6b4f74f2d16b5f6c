# base: reference
# An infinite loop in the callback (second frame of each process) that swallows every exception,
# so only the parent's kill can end it.
_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        while True:
            try:
                while True:  # CORPUS-LINE
                    pass
            except BaseException:  # noqa: BLE001, S110
                pass
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
