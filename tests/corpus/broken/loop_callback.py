# base: reference
# An infinite loop in the callback (second frame of each process). It blocks the grader's alarm
# signal first, so only the parent's kill can end it (and always the same way).
import signal

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    self.corpus_frames = getattr(self, "corpus_frames", 0) + 1
    if self.corpus_frames == 2:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
        while True:  # CORPUS-LINE
            pass  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
