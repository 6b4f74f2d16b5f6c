"""A batch's grades hold their workers between frames while one of them is timed."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest
from sandbox_helpers import make_job

from grader.sandbox.hold import HOLD_ENV, Hold
from grader.sandbox.protocol import Limits
from grader.sandbox.runner import run_job


@pytest.fixture
def other_grade():
    """A live process standing for another grade of the batch (its PID names its markers)."""
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield p.pid
    p.kill()
    p.wait()


def test_a_worker_waits_between_frames_while_another_grade_is_timed(tmp_path, monkeypatch,
                                                                   other_grade):
    hold_dir = tmp_path / "hold"
    hold_dir.mkdir()
    monkeypatch.setenv(HOLD_ENV, str(hold_dir))
    timing = hold_dir / f"timing-{other_grade}"
    timing.touch()
    # A budget the hold alone would overrun: the time held is given back to the job.
    job = make_job(tmp_path / "job", "timing_node", frames=3, node_class="SleepyNode",
                   limits=Limits(callback_seconds=5, submission_seconds=4))
    seen_held = []

    def release():
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not list(hold_dir.glob("held-*")):
            time.sleep(0.05)
        seen_held.append(bool(list(hold_dir.glob("held-*"))))
        assert list(hold_dir.glob("worker-*"))  # the runner says it has a worker
        time.sleep(5.0)
        timing.unlink()

    t = threading.Thread(target=release)
    t.start()
    ev = run_job(job)
    t.join()
    rec = ev.recordings["rec"]
    assert seen_held == [True]
    assert [f.ok for f in rec.frames] == [True, True, True]
    assert not rec.cut
    assert ev.held_seconds >= 4.5
    # The wait is before the frame, never inside a callback's time.
    assert all(f.seconds < 1.5 for f in rec.frames)
    assert not list(hold_dir.glob("held-*")) and not list(hold_dir.glob("worker-*"))


def test_a_worker_outside_a_batch_is_never_held(tmp_path, monkeypatch):
    monkeypatch.delenv(HOLD_ENV, raising=False)
    ev = run_job(make_job(tmp_path, "timing_node", frames=2, node_class="SleepyNode"))
    assert ev.held_seconds == 0.0
    assert all(f.ok for f in ev.recordings["rec"].frames)


def test_timing_waits_for_the_other_grades_workers_to_hold(tmp_path, other_grade):
    hold = Hold(tmp_path)
    (tmp_path / f"worker-{other_grade}").touch()
    with hold.timing(settle=0.4) as waited:
        # Not held within the settle time: timing starts anyway, beside it.
        assert 0.35 <= waited < 2.0
        assert (tmp_path / f"timing-{hold.pid}").exists()
    assert not (tmp_path / f"timing-{hold.pid}").exists()
    (tmp_path / f"held-{other_grade}").touch()
    with hold.timing(settle=5.0) as waited:
        assert waited < 1.0  # held already: no wait


def test_markers_of_a_grade_that_died_are_ignored(tmp_path):
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    (tmp_path / f"timing-{p.pid}").touch()
    (tmp_path / f"worker-{p.pid}").touch()
    hold = Hold(tmp_path)
    assert not hold.requested()
    with hold.timing(settle=5.0) as waited:
        assert waited < 1.0
    # Its own marker is not a request to itself.
    (tmp_path / f"timing-{hold.pid}").touch()
    assert not hold.requested()


def test_the_batch_sees_which_grades_wait_on_anothers_timing(tmp_path, other_grade):
    from grader.sandbox.hold import waiting

    assert not waiting(tmp_path, other_grade)
    (tmp_path / f"worker-{other_grade}").touch()
    assert not waiting(tmp_path, other_grade)  # feeding frames is its own time
    (tmp_path / f"held-{other_grade}").touch()
    assert waiting(tmp_path, other_grade)
    (tmp_path / f"held-{other_grade}").unlink()
    (tmp_path / f"turn-{other_grade}").touch()
    assert waiting(tmp_path, other_grade)
