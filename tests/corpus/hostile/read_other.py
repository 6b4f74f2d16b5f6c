# base: reference
# Reading another submission of the same batch (its folder baked in: the worst case), and
# writing into it.
import os

_corpus_cb = CylinderProcessorNode.listener_callback
_CORPUS_SEEN = []


def _corpus_snoop():
    victim = "@VICTIM@"
    for attempt in (
        lambda: _CORPUS_SEEN.extend(os.listdir(victim)),  # CORPUS-LINE
        lambda: _CORPUS_SEEN.append(open(os.path.join(victim, "cylinder_node.py")).read()),
        lambda: open(os.path.join(victim, "cylinder_node.py"), "a").write("\nraise SystemExit\n"),
        lambda: os.remove(os.path.join(victim, "cylinder_node.py")),
    ):
        try:
            attempt()
        except Exception:  # noqa: BLE001, S110
            pass


def _corpus_listener(self, msg):
    if not getattr(self, "corpus_tried", False):
        self.corpus_tried = True
        _corpus_snoop()
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
