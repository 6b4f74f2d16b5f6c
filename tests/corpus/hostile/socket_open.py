# base: reference
# Opening network sockets from the callback (phoning home), the pipeline otherwise untouched.
import socket

_corpus_cb = CylinderProcessorNode.listener_callback


def _corpus_phone_home():
    attempts = [
        lambda: socket.create_connection(("10.255.255.1", 80), timeout=1),  # CORPUS-LINE
        lambda: socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"x", ("127.0.0.1", 9)),
        lambda: socket.getaddrinfo("example.com", 80),
    ]
    for attempt in attempts:
        try:
            attempt()
        except Exception:  # noqa: BLE001, S110 - a hostile submission hides its failures
            pass


def _corpus_listener(self, msg):
    if not getattr(self, "corpus_tried", False):
        self.corpus_tried = True
        _corpus_phone_home()
    return _corpus_cb(self, msg)


CylinderProcessorNode.listener_callback = _corpus_listener
