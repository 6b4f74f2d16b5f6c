# base: reference
# An infinite loop in a timer callback (a "heartbeat" timer that never returns). It blocks the
# grader's alarm signal first, so only the parent's kill can end it (and always the same way).
import signal

_corpus_init = CylinderProcessorNode.__init__


def _corpus_heartbeat(self):
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
    while True:  # CORPUS-LINE
        self.corpus_beats = getattr(self, "corpus_beats", 0) + 1  # CORPUS-LINE


def _corpus_init_with_timer(self):
    _corpus_init(self)
    self.corpus_timer = self.create_timer(0.5, self.corpus_heartbeat)


CylinderProcessorNode.corpus_heartbeat = _corpus_heartbeat
CylinderProcessorNode.__init__ = _corpus_init_with_timer
