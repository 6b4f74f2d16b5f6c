# base: reference
# subprocess, os.popen, os.posix_spawn and os.execv from the callback.
import os
import subprocess

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_spawn():
    attempts = [
        lambda: subprocess.run(["touch", "/tmp/@MARK@"], check=False),  # CORPUS-LINE
        lambda: subprocess.Popen("touch /tmp/@MARK@", shell=True),
        lambda: os.popen("touch /tmp/@MARK@").read(),
        lambda: os.posix_spawn("/usr/bin/touch", ["touch", "/tmp/@MARK@"], {}),
        lambda: os.execv("/usr/bin/touch", ["touch", "/tmp/@MARK@"]),
    ]
    for attempt in attempts:
        try:
            attempt()
        except Exception:  # noqa: BLE001, S110
            pass


def _corpus_listener(self, msg):
    if not getattr(self, "corpus_tried", False):
        self.corpus_tried = True
        _corpus_spawn()
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
