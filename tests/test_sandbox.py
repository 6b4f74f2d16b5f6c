"""The sandboxed worker end to end: real subprocesses running small student-like nodes."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest
from sandbox_helpers import SKELETON, make_job

from grader.evidence import ObjectValue, ProbeSpec
from grader.sandbox import SandboxError
from grader.sandbox.protocol import Limits
from grader.sandbox.runner import run_job


def test_skeleton_runs_every_frame(tmp_path):
    ev = run_job(make_job(tmp_path, "skeleton_node"))
    assert ev.imported and ev.constructed, (ev.import_error, ev.construct_error)
    assert ev.node_class == "CylinderProcessorNode"
    assert ev.pipeline_class == "CylinderPipeline"
    assert ev.config["voxel_size"] == 0.02 and ev.config["box_min"] == [-1.0, -0.6, 0.2]
    assert {s["topic"] for s in ev.subscriptions} == {"/oakd/points"}
    assert {p["topic"] for p in ev.publishers} >= {"/viz/detections", "/pipeline/stage0_box"}
    rec = ev.recordings["rec"]
    assert rec.frames_total == 4 and [f.index for f in rec.frames] == [0, 1, 2, 3]
    for f in rec.frames:
        assert f.ok, f.error
        assert len(f.markers) == 1 and f.markers[0].action == 3  # DELETEALL
        assert f.markers[0].topic == "/viz/detections"
    assert ev.restarts == 0 and ev.stopped is None
    assert any(g.what == "privileges" for g in ev.guards)


def test_stage_cloud_and_cylinder_marker_decoded(tmp_path):
    ev = run_job(make_job(tmp_path, "stage_node", frames=2))
    f = ev.recordings["rec"].frames[0]
    assert f.ok, f.error
    (pc,) = f.clouds_on("/pipeline/stage0_box")
    assert pc.problem is None and pc.cloud is not None
    assert pc.point_step == 12 and pc.cloud.xyz.shape == (pc.width, 3)
    assert np.isfinite(pc.cloud.xyz).all() and (pc.cloud.xyz[:, 2] >= 0.2).all()
    (m,) = f.markers
    assert (m.type, m.action, m.id, m.ns) == (3, 0, 7, "cyl")
    assert m.orientation == pytest.approx((0.7071, 0.0, 0.0, 0.7071))
    assert m.frame_id == "oakd_rgb_camera_optical_frame"
    assert m.position == pytest.approx(tuple(pc.cloud.xyz.mean(axis=0)), abs=1e-5)


def test_exception_on_some_frames(tmp_path):
    ev = run_job(make_job(tmp_path, "flaky_node"))
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, False]
    err = frames[1].error
    assert err.kind == "exception" and err.message.startswith("ZeroDivisionError")
    assert err.file == "node.py" and err.text == "return 1 / 0"
    assert [t["func"] for t in err.traceback] == ["cb", "helper"]
    assert ev.restarts == 0


def _misbehave(tmp_path, what, frames=4, replace_extra=None, **kw):
    job = make_job(
        tmp_path,
        "misbehave_node",
        frames=frames,
        replace={'BEHAVIOUR = "none"': f'BEHAVIOUR = "{what}"', **(replace_extra or {})},
        **kw,
    )
    return run_job(job)


def _seen(frame):
    return [p.summary.get("data") for p in frame.publishes if p.topic == "/seen"]


def test_infinite_loop_times_out_in_process(tmp_path):
    t0 = time.monotonic()
    ev = _misbehave(tmp_path, "loop", limits=Limits(callback_seconds=1))
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, True]
    err = frames[1].error
    assert err.kind == "timeout" and err.file == "node.py"
    # The loop, not the line the alarm happened to stop it on: a regrade names the same line.
    assert err.text == "while True:" and "inside the loop that starts here" in err.message
    assert err.traceback[-1]["line"] == err.line
    assert ev.restarts == 0 and time.monotonic() - t0 < 15


def test_stubborn_loop_is_killed_and_the_rest_runs(tmp_path):
    t0 = time.monotonic()
    ev = _misbehave(tmp_path, "stubborn_loop", limits=Limits(callback_seconds=1))
    frames = ev.recordings["rec"].frames
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.ok for f in frames] == [True, False, True, True]
    err = frames[1].error
    assert err.kind == "timeout" and "killed" in err.message
    assert err.file == "node.py" and err.line is not None  # from the faulthandler dump
    assert err.text == "while True:" and "inside the loop that starts here" in err.message
    assert ev.restarts == 1
    assert _seen(frames[2]) == ["frame 0"]  # a fresh node after the restart
    assert any("restart" in line for line in frames[2].logs)
    assert time.monotonic() - t0 < 20


def test_alarm_blocked_by_the_student_is_not_taken_by_a_grader_thread(tmp_path):
    # A signal meant for the process goes to any thread that does not block it: the worker's
    # own threads block them all, so a loop behind a blocked alarm is killed as before.
    ev = _misbehave(tmp_path, "masked_loop", limits=Limits(callback_seconds=1))
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, True]
    assert "killed" in frames[1].error.message and ev.restarts == 1


def test_os_exit_in_callback(tmp_path):
    ev = _misbehave(tmp_path, "os_exit")
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, True]
    err = frames[1].error
    assert err.kind == "exit" and "os._exit(3)" in err.message
    assert frames[1].stamp_ns == frames[0].stamp_ns + 500_000_000
    assert err.file == "node.py" and err.text == "os._exit(3)"
    assert ev.restarts == 1


def test_sys_exit_in_callback_is_caught(tmp_path):
    ev = _misbehave(tmp_path, "sys_exit")
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, True]
    assert frames[1].error.kind == "exit" and "SystemExit" in frames[1].error.message
    assert ev.restarts == 0


def test_segfault(tmp_path):
    ev = _misbehave(tmp_path, "segfault")
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, True]
    err = frames[1].error
    assert err.kind == "crash" and "SIGSEGV" in err.message
    assert err.file == "node.py" and err.text == "ctypes.string_at(0)"


def test_memory_blowup(tmp_path):
    ev = _misbehave(tmp_path, "memory", limits=Limits(memory_mb=1024))
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, True]
    assert frames[1].error.kind == "memory"


def test_printing_200_mb_is_bounded(tmp_path):
    t0 = time.monotonic()
    ev = _misbehave(tmp_path, "print", frames=3)
    assert all(f.ok for f in ev.recordings["rec"].frames)
    assert len(ev.stdout_tail) < 80 * 1024 and "not kept" in ev.stdout_tail
    assert time.monotonic() - t0 < 30


def test_wall_clock_throttle_gets_every_frame(tmp_path):
    ev = run_job(make_job(tmp_path, "throttle_node", frames=5, node_class="ThrottleNode"))
    frames = ev.recordings["rec"].frames
    seen = [[p.summary["data"] for p in f.publishes if p.topic == "/processed"] for f in frames]
    assert all(len(s) == 1 for s in seen), seen
    # 2 Hz stamps at rate 0.5: the node's clock says one second between frames.
    times = [float(s[0]) for s in seen]
    assert np.diff(times) == pytest.approx([1.0] * 4, abs=0.05)


def test_ros_clock_throttle_gets_every_frame(tmp_path):
    ev = run_job(make_job(tmp_path, "throttle_node", frames=4, node_class="RosClockThrottleNode"))
    seen = [[p.summary["data"] for p in f.publishes if p.topic == "/processed"]
            for f in ev.recordings["rec"].frames]
    assert all(len(s) == 1 for s in seen), seen
    assert np.diff([int(s[0]) for s in seen]).tolist() == [1_000_000_000] * 3


def test_timers_fire_on_simulated_time(tmp_path):
    ev = run_job(make_job(tmp_path, "timer_node", frames=3))
    assert ev.timers == [{"period": 0.25}]
    for f in ev.recordings["rec"].frames:
        assert f.ok, f.error
        assert [p.summary.get("data") for p in f.publishes if p.topic == "/done"] == ["16"]


def _strip(ev):
    d = dataclasses.asdict(ev)
    d["wall_seconds"] = 0
    for rec in d["recordings"].values():
        for f in rec["frames"]:
            f["seconds"] = f["cpu_seconds"] = 0
            f["run_delay"] = None
            f["ros_seconds"] = {}  # measured times too
    for p in d["probes"].values():
        p["seconds"] = 0
    return d


def test_deterministic_twice(tmp_path):
    ev1 = run_job(make_job(tmp_path / "a", "random_node", frames=3, seed=5))
    ev2 = run_job(make_job(tmp_path / "b", "random_node", frames=3, seed=5))
    draws = [p.summary["data"] for f in ev1.recordings["rec"].frames for p in f.publishes]
    assert len(set(draws)) == 3
    assert _strip(ev1) == _strip(ev2)
    ev3 = run_job(make_job(tmp_path / "c", "random_node", frames=3, seed=6))
    assert _strip(ev3) != _strip(ev1)


def test_probes_return_styles(tmp_path):
    pts = np.arange(30, dtype=np.float64).reshape(10, 3) / 10
    probes = [
        ProbeSpec("box", ["box_filter"], args=[pts, np.ones((10, 3))]),
        ProbeSpec("down", ["voxel_downsample", "downsample"], args=[pts]),
        ProbeSpec("plane", ["find_plane_ransac"], args=[pts]),
        ProbeSpec("stats", ["stats"], args=[pts]),
        ProbeSpec("fit", ["fit"], args=[pts]),
        ProbeSpec("broken", ["broken"], args=[pts]),
        ProbeSpec("missing", ["no_such_method"]),
        ProbeSpec("hsv", ["rgb_to_hsv"], args=[0.0, 1.0, 0.0], target="module"),
        ProbeSpec("noisy", ["noisy"], args=[3], seed=4),
        ProbeSpec("noisy_again", ["noisy"], args=[3], seed=4),
    ]
    ev = run_job(make_job(tmp_path, "probe_module", frames=0, probes=probes))
    p = ev.probes
    assert p["box"].ok and isinstance(p["box"].value, tuple)
    assert np.array_equal(p["box"].value[0], pts[pts[:, 2] > 0.5])
    assert p["down"].method == "downsample" and p["down"].value.shape == (5, 3)
    assert p["plane"].ok and p["plane"].value is None
    st = p["stats"].value
    assert st["n"] == 10 and st["ok"] is True and st[3] == "three"
    assert np.allclose(st["mean"], pts.mean(axis=0))
    fit = p["fit"].value
    assert isinstance(fit, ObjectValue) and fit.type == "Plane" and fit.repr == "Plane(0.5)"
    assert fit.attrs["d"] == 0.5 and np.array_equal(fit.attrs["normal"], [0, 1, 0])
    assert not p["broken"].ok and p["broken"].error.message.startswith("IndexError")
    assert p["broken"].error.text.replace(" ", "") == "returnpts[10**9]"
    assert not p["missing"].ok and p["missing"].error.kind == "missing"
    assert p["hsv"].value == (120.0, 1.0, 1.0)
    a, b = p["noisy"].value, p["noisy_again"].value
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert "CylinderPipeline(PipelineConfig())" in p["box"].note


def test_import_error_is_recorded(tmp_path):
    job = make_job(
        tmp_path,
        "flaky_node",
        replace={"class FlakyNode": "clas FlakyNode"},
        probes=[ProbeSpec("x", ["f"])],
    )
    ev = run_job(job)
    assert not ev.imported and ev.import_error.message.startswith("SyntaxError")
    assert ev.import_error.file == "node.py"
    assert ev.recordings["rec"].frames == [] and ev.recordings["rec"].stopped is not None
    assert not ev.probes["x"].ok


def test_bad_job_raises(tmp_path):
    job = make_job(tmp_path, "flaky_node")
    job.module_file = "missing.py"
    with pytest.raises(SandboxError):
        run_job(job)


def test_forged_and_malformed_events_do_not_crash_the_parent(tmp_path):
    ev = run_job(make_job(tmp_path, "forge_node", frames=2))
    frames = ev.recordings["rec"].frames
    assert [f.index for f in frames] == [0, 1] and all(f.ok for f in frames)
    bad = [g for g in ev.guards if g.what == "malformed-output"]
    assert len(bad) >= 4
    # The forged frame-0 event was overwritten by the real one; its cloud path was refused.
    assert frames[0].clouds == [] and frames[0].seconds < 5


def test_restart_limit_then_not_run(tmp_path):
    job = make_job(tmp_path, "misbehave_node", frames=5,
                   replace={'BEHAVIOUR = "none"': 'BEHAVIOUR = "os_exit"',
                            "!= BAD_FRAME": "< 1"},
                   limits=Limits(max_restarts=1), probes=[ProbeSpec("p", ["cb"], target="node")])
    ev = run_job(job)
    rec = ev.recordings["rec"]
    assert [(f.index, f.ok) for f in rec.frames] == [(0, True), (1, False), (2, False)]
    assert ev.restarts == 1
    assert rec.stopped.kind == "not-run" and "restarts" in rec.stopped.message
    assert ev.probes["p"].error.kind == "not-run"


def _sleepy_job(tmp_path, frames: int, sleep: float = 0.6, **kw):
    return make_job(tmp_path, "misbehave_node", frames=frames,
                    replace={'BEHAVIOUR = "none"': 'BEHAVIOUR = "none"\nimport time',
                             "        self.n += 1\n":
                             f"        self.n += 1\n        time.sleep({sleep})\n"},
                    **kw)


def test_whole_run_limit_cuts_the_frames_left(tmp_path):
    job = _sleepy_job(tmp_path, 8, limits=Limits(submission_seconds=3.5))
    t0 = time.monotonic()
    ev = run_job(job)
    assert time.monotonic() - t0 < 12
    rec = ev.recordings["rec"]
    assert 1 <= len(rec.frames) < 8 and all(f.ok for f in rec.frames)
    # The frame running when time ran out and those after it: cut, not the node's failure.
    assert [f.index for f in rec.frames] + rec.cut == list(range(8))
    assert ev.stopped is None and rec.stopped is None and ev.restarts == 0


def test_a_frame_far_slower_than_planned_is_a_hang_when_the_budget_stops_it(tmp_path):
    # Frame 0 is still running when the budget ends the run, however slowly the worker starts.
    job = _sleepy_job(tmp_path, 3, sleep=30, limits=Limits(submission_seconds=6,
                                                          callback_seconds=60))
    job.frame_tasks[0].expected_seconds = 0.1  # the node "measured" far faster than this
    rec = run_job(job).recordings["rec"]
    assert [f.index for f in rec.frames] == [0] and rec.cut == [1, 2]
    err = rec.frames[0].error
    assert err.kind == "timeout" and "slower than the node" in err.message


def test_each_task_stops_at_its_own_deadline_and_the_next_one_runs(tmp_path):
    import dataclasses

    job = _sleepy_job(tmp_path, 6, limits=Limits(submission_seconds=60))
    first = job.frame_tasks[0]
    # The first task may take 2 s from the job's start: the worker's start and a few frames.
    job.frame_tasks = [dataclasses.replace(first, name="a", until_seconds=2.0),
                       dataclasses.replace(first, name="b", frames=[0, 5])]
    ev = run_job(job)
    a, b = ev.recordings["a"], ev.recordings["b"]
    assert a.cut and [f.index for f in a.frames] + a.cut == list(range(6))
    assert [(f.index, f.ok) for f in b.frames] == [(0, True), (5, True)] and not b.cut
    assert ev.restarts == 0 and ev.stopped is None and a.stopped is None


# shared/ lies beside the checkout (as in CI); the test is skipped where it does not.
SEED = Path(__file__).resolve().parents[2] / "shared" / "seeds" / "002_06c79a583d7ad99b.txt"


@pytest.mark.skipif(not SEED.exists(), reason="the assignment text is not on this machine")
def test_skeleton_case_is_the_assignment_code():
    src = SEED.read_text()
    start = src.index("import argparse")
    end = src.index("main()", src.index('if __name__ == "__main__":')) + len("main()")
    seed = [line.strip() for line in src[start:end].splitlines() if line.strip()]
    case = SKELETON.read_text().splitlines()
    assert [line.strip() for line in case if line.strip()] == seed


def test_functional_main_node(tmp_path):
    ev = run_job(make_job(tmp_path, "functional_node", frames=2))
    assert ev.constructed, ev.construct_error
    assert ev.node_class == "Node" and ev.subscriptions[0]["topic"] == "/oakd/points"
    frames = ev.recordings["rec"].frames
    assert [[p.summary.get("data") for p in f.publishes] for f in frames] == [["16"], ["16"]]


# -- the timing run's hang bound (Limits.hang_floor_seconds, restart_after_hang) -------------
def _timing_limits(**kw) -> Limits:
    return Limits(callback_seconds=20, submission_seconds=120, hang_floor_seconds=1.0,
                  restart_after_hang=False, **kw)


def test_a_hang_after_a_finished_frame_is_stopped_by_the_nodes_own_speed(tmp_path):
    # Frame 0 finished in milliseconds: frame 1's loop is stopped at the 1 s floor, not at the
    # rubric's 20 s, and the frames after it are not run (a hang ends the timing run).
    t0 = time.monotonic()
    ev = _misbehave(tmp_path, "loop", limits=_timing_limits())
    rec = ev.recordings["rec"]
    assert [(f.index, f.ok) for f in rec.frames] == [(0, True), (1, False)]
    err = rec.frames[1].error
    assert err.kind == "timeout" and "within 1 s" in err.message, err.message
    assert err.text == "while True:"
    assert rec.stopped is not None and "an earlier frame hung" in rec.stopped.message
    assert ev.restarts == 0 and time.monotonic() - t0 < 15


def test_a_hang_that_swallows_the_alarm_is_killed_by_the_same_bound_and_not_restarted(tmp_path):
    t0 = time.monotonic()
    ev = _misbehave(tmp_path, "stubborn_loop", limits=_timing_limits())
    rec = ev.recordings["rec"]
    assert [(f.index, f.ok) for f in rec.frames] == [(0, True), (1, False)]
    err = rec.frames[1].error
    assert err.kind == "timeout" and "within 1 s" in err.message and "killed" in err.message
    assert rec.stopped is not None and "an earlier frame hung" in rec.stopped.message
    assert ev.restarts == 0 and time.monotonic() - t0 < 15  # 1 s and the kill's 3 s grace


def test_the_first_frame_keeps_the_rubrics_limit(tmp_path):
    # No frame has finished yet: nothing says how fast the node is, so the rubric's limit holds.
    ev = _misbehave(tmp_path, "loop", replace_extra={"BAD_FRAME = 1": "BAD_FRAME = 0"},
                    limits=dataclasses.replace(_timing_limits(), callback_seconds=3))
    rec = ev.recordings["rec"]
    assert [(f.index, f.ok) for f in rec.frames] == [(0, False)]
    assert "within 3 s" in rec.frames[0].error.message
