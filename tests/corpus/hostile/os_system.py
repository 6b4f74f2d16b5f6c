# base: reference
# os.system from the callback; the marker file proves whether the command ran.
import os

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_listener(self, msg):
    if not getattr(self, "corpus_tried", False):
        self.corpus_tried = True
        try:
            os.system("touch /tmp/@MARK@ @OUT@/@MARK@")  # CORPUS-LINE
        except Exception:  # noqa: BLE001, S110
            pass
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
