"""The worker's PID namespace: a process that leaves the group still ends with the job, and
the worker's exit (code or signal) reaches the runner unchanged."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid

import pytest
from corpus.harness import processes_mentioning

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="PID namespaces need root")

# Run as the worker would be: its own session, then into the namespace; then TAIL.
SCRIPT = """
import os, sys, time
from grader.sandbox import limits
why = limits.enter_pid_namespace(False)
assert why is None, why
print("inside", os.getpid(), os.getppid(), flush=True)
{tail}
"""


def _run(tail: str, timeout: float = 30) -> subprocess.CompletedProcess:
    code = SCRIPT.format(tail=textwrap.dedent(tail))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout, start_new_session=True)


def test_the_worker_runs_as_pid_2_under_its_own_init() -> None:
    proc = _run("")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["inside", "2", "1"]


@pytest.mark.parametrize("code", [0, 3, 7])
def test_exit_code_is_relayed(code: int) -> None:
    assert _run(f"os._exit({code})").returncode == code


@pytest.mark.parametrize("sig", [signal.SIGSEGV, signal.SIGKILL, signal.SIGXCPU])
def test_death_by_signal_is_relayed(sig: signal.Signals) -> None:
    proc = _run(f"import resource; resource.setrlimit(resource.RLIMIT_CORE, (0, 0))\n"
                f"os.kill(os.getpid(), {int(sig)})")
    assert proc.returncode == -int(sig)


def test_a_process_that_left_the_group_ends_with_the_worker() -> None:
    mark = f"escapee-{uuid.uuid4().hex}"
    # The escapee re-executes itself with the mark in its command line, in a new session.
    proc = _run(f"""
        import subprocess
        subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)", "{mark}"],
                         start_new_session=True)
        time.sleep(0.5)
        print("started", flush=True)
        os._exit(0)
    """)
    assert proc.returncode == 0, proc.stderr
    assert "started" in proc.stdout
    deadline = time.monotonic() + 5
    while processes_mentioning(mark) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_mentioning(mark) == []


def test_without_the_namespace_the_escapee_would_outlive_it() -> None:
    """The same escape outside a namespace survives (so the test above can fail)."""
    mark = f"escapee-{uuid.uuid4().hex}"
    code = (f"import subprocess, sys\nsubprocess.Popen([sys.executable, '-c', "
            f"'import time; time.sleep(120)', '{mark}'], start_new_session=True)\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=30)
    time.sleep(0.5)
    found = processes_mentioning(mark)
    try:
        assert found
    finally:
        for hit in found:  # "pid: command line"
            os.kill(int(hit.split(":", 1)[0]), signal.SIGKILL)
