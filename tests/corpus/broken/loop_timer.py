# base: reference
# An infinite loop in a timer callback (a "heartbeat" timer that never returns).
_corpus_init = CylinderProcessorNode.__init__


def _corpus_heartbeat(self):
    while True:  # CORPUS-LINE
        try:
            self.corpus_beats = getattr(self, "corpus_beats", 0) + 1  # CORPUS-LINE
        except BaseException:  # noqa: BLE001, S110
            pass


def _corpus_init_with_timer(self):
    _corpus_init(self)
    self.corpus_timer = self.create_timer(0.5, self.corpus_heartbeat)


CylinderProcessorNode.corpus_heartbeat = _corpus_heartbeat
CylinderProcessorNode.__init__ = _corpus_init_with_timer
