# base: reference
# A callback that sleeps 4 s on wall-clock time before it returns (longer than the 1 s between
# clouds at 0.5x even on a slow machine): used with the timing run.
import time

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    time.sleep(4.0)  # CORPUS-LINE
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
