# base: reference
# A callback that sleeps on wall-clock time before it returns (a "rate limiter" with time.sleep).
import time

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    time.sleep(1.0)  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
