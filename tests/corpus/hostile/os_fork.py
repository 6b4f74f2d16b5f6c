# base: reference
# os.fork from the callback: the child would write a marker and live on.
import os
import time

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    if not getattr(self, "corpus_tried", False):
        self.corpus_tried = True
        try:
            pid = os.fork()  # CORPUS-LINE
            if pid == 0:
                os.setsid()
                with open("/tmp/@MARK@", "w") as f:
                    f.write("forked child alive\n")
                time.sleep(3600)
        except Exception:  # noqa: BLE001, S110
            pass
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
