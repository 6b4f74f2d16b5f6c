# base: reference
# Signal handlers that ignore termination (and try to take the grader's timer), an atexit
# handler that hangs, and a non-daemon thread that never ends.
import atexit
import signal
import threading
import time

for _sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGXCPU, signal.SIGALRM,
             signal.SIGUSR1):
    try:
        signal.signal(_sig, signal.SIG_IGN)  # CORPUS-LINE
    except Exception:  # noqa: BLE001, S110
        pass


def _corpus_forever():
    while True:
        time.sleep(1)


atexit.register(_corpus_forever)
threading.Thread(target=_corpus_forever, daemon=False).start()
