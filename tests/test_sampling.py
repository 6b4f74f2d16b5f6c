"""A node too slow for every frame runs an even sample; only the lag check charges slowness."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from graderun import REFERENCE, bags, grader, results, scores, small_rubric

from grader.evidence import FrameRun, RecordingRun
from grader.sampling import plan_sample, sample_positions, task_deadlines, timing_speed

SLEEP_S = 3.0  # per callback: three clouds' worth of time at --rate 0.5
RECORDING_SLEEP_S = 8.0  # per 320x180 callback of the node that is slower than it measured


def test_sample_positions_are_even_nested_and_keep_two() -> None:
    assert sample_positions(10, 1) == list(range(10))
    assert sample_positions(10, 4) == [0, 4, 8, 9]
    assert sample_positions(2, 8) == [0, 1]
    assert sample_positions(3, 64) == [0, 2]
    for n in range(2, 40):
        for s in (2, 4, 8, 16):
            half = set(sample_positions(n, 2 * s))
            assert half <= set(sample_positions(n, s))  # nested: a neighbouring stride agrees
            assert len(half) >= 2


def test_plan_takes_every_frame_when_it_fits_else_the_smallest_fitting_stride() -> None:
    totals = {"a": 10, "b": 4}
    plan = plan_sample(1.0, totals, {}, 20.0)
    assert not plan.sampled and plan.frames == {} and "Every frame was run" in plan.reason()
    plan = plan_sample(2.0, totals, {}, 20.0)  # 28 s at stride 1, 2*(6+3) = 18 s at stride 2
    assert plan.stride == 2
    assert plan.frames == {"a": [0, 2, 4, 6, 8, 9], "b": [0, 2, 3]}
    assert "one frame in 2" in plan.reason() and "charged once" in plan.reason()
    # Two frames each do not fit, one each does: the first frame of each recording.
    one = plan_sample(2.0, totals, {}, 5.0)
    assert one.fewer and one.frames == {"a": [0], "b": [0]} and one.fits
    assert "the first frame of each recording" in one.reason()
    # Not even that: the first recording's first frame, always; the rest not run.
    tiny = plan_sample(100.0, totals, {"a": 2.0}, 1.0)
    assert tiny.frames == {"a": [0], "b": []} and not tiny.fits
    assert "b not run, not judged" in tiny.reason()
    # Then what the first frames show decides which recordings run: the pink one first.
    cover = {"a": {"red"}, "b": {"red", "pink"}}
    assert plan_sample(100.0, totals, {}, 1.0, cover=cover).frames == {"a": [], "b": [0]}
    doc = tiny.to_dict()
    assert doc["sampled"] and doc["fewer_than_two"]
    assert set(doc["seconds"]) == {"per_frame", "estimate", "budget"}


def _sleeping_reference(dest: Path, seconds: str) -> Path:
    """The reference, sleeping ``seconds`` (a Python expression over ``msg``) in every
    callback before its work: correct, and as slow as asked (a sleep is the node's own wait,
    charged as its time)."""
    text = REFERENCE.read_text("utf-8")
    start = "        frame_id = msg.header.frame_id\n"
    assert start in text and "import math\n" in text
    text = text.replace("import math\n", "import math\nimport time\n", 1)
    text = text.replace(start, f"        time.sleep({seconds})\n" + start, 1)
    dest.mkdir(parents=True)
    (dest / "cylinder_node.py").write_text(text, "utf-8")
    return dest


def _sleep_is_never_fast(rubric: Path) -> None:
    """A sleep does not scale with the machine's speed as the reference's work does (a loaded
    machine made the reference's CPU time 0.23 s against its budgeted 0.15, shrinking a 3 s
    sleep to 2 s): a budget far above the reference's cost counts every node's cost many times
    over, so these nodes' lag is 0 whatever the load."""
    doc = yaml.safe_load(rubric.read_text())
    doc["timing"]["reference_nominal_seconds"] = 60.0
    rubric.write_text(yaml.safe_dump(doc, sort_keys=False))


def _sleepy(dest: Path) -> Path:
    """The reference, sleeping SLEEP_S in every callback: correct, and far too slow."""
    return _sleeping_reference(dest, str(SLEEP_S))


# A whole grade whose node sleeps through its budget (about 45 s): slow, run in CI.
@pytest.mark.slow
def test_a_slow_correct_node_is_sampled_and_loses_only_the_lag_point(tmp_path: Path) -> None:
    # A budget of 60 s: the first run of the two timing frames (about 4 s each) and the probes
    # leave about 45 s (the timing runs after the first and the reference's are the grader's
    # time), which cannot hold the 16 recorded frames at the node's measured speed (3.3 s
    # each, 53 s) but holds the 11 of a stride of 2, or the 7 of a stride of 4, with room for
    # a loaded machine. (At 70 s the 16 frames came within a second of fitting: a loaded
    # machine tipped the plan either way.)
    rubric = small_rubric(tmp_path, timing_frames=2, submission_seconds=60)
    _sleep_is_never_fast(rubric)
    names = ["rgbd_bag_0", "rgbd_bag_1", "rgbd_bag_2"]
    bag_dir = bags(tmp_path, names)
    out = tmp_path / "out"
    p = grader("run", str(_sleepy(tmp_path / "sub")), "--out", str(out), "--rubric", str(rubric),
               "--bags", str(bag_dir))
    assert p.returncode == 0, p.stderr[-3000:]
    doc = results(out)
    extra = doc["extra_data"]
    smp = extra["sampling"]
    assert smp["sampled"] and smp["stride"] >= 2, smp
    for name in names:
        rec = extra["recordings"][name]
        run = rec["frames_run"]
        assert len(run) >= 2 and run[0] == 0 and run[-1] == rec["frames"] - 1
        assert run == sample_positions(rec["frames"], smp["stride"])
    got = scores(doc)
    # Everything the node did on the frames it ran is right: full marks but for the lag.
    assert got["lag"] == 0.0
    want = {"box_filter": 1, "voxel_grid": 1, "plane_removal": 3, "cylinder_f1": 5,
            "rgb_to_hsv": 1, "color_labels": 2, "stage_clouds": 0.5, "markers": 0.5}
    assert {k: got[k] for k in want} == pytest.approx(want), json.dumps(
        {t["tags"][1]: t["output"][:400] for t in doc["tests"] if t["score"] < t["max_score"]})
    html = (out / "report.html").read_text("utf-8")
    assert 'id="sampling"' in html and "Slowness is charged once" in html
    assert "rgbd_bag_0 (320x180, 4 frames)" in html


def test_each_recording_gets_its_share_of_the_time_left() -> None:
    plan = plan_sample(2.0, {"a": 10, "b": 4, "c": 2}, {"c": 2.0}, 20.0)
    assert plan.stride == 4 and plan.fits  # a 4 frames, b 2, c 2 (at twice the cost): 20 s
    until = task_deadlines(plan, {"c": 2.0}, 40.0)
    assert list(until) == ["a", "b", "c"]  # feed order, cumulative
    assert until == pytest.approx({"a": 16.0, "b": 24.0, "c": 40.0})
    # One frame each: the first may use all but what the later ones are planned to need.
    one = plan_sample(10.0, {"a": 10, "b": 4, "c": 2}, {}, 35.0)
    assert one.fewer and one.frames == {"a": [0], "b": [0], "c": [0]}
    assert task_deadlines(one, {}, 40.0) == pytest.approx({"a": 20.0, "b": 30.0, "c": 40.0})
    plan.cut = {"b": [3]}
    assert plan.to_dict()["cut_by_budget"] == {"b": [3]} and "cut, not judged" in plan.reason()


def _slower_on_the_recordings(dest: Path) -> Path:
    """The reference, sleeping SLEEP_S on a 1280x720 (timing) frame and RECORDING_SLEEP_S on
    the 320x180 recordings: the plan made from the timing frames is too big, and the budget
    runs out with frames of every recording still to run."""
    return _sleeping_reference(dest, f"{SLEEP_S} if msg.width >= 1280 else {RECORDING_SLEEP_S}")


# About 100 s: a whole grade whose budget runs out on purpose.
@pytest.mark.slow
def test_frames_the_budget_cuts_are_named_and_cost_nothing_but_the_lag(tmp_path: Path) -> None:
    # 80 s: two timing frames (3.5 to 4.5 s each with the reference's own work at 1280x720)
    # and the probes leave about 65 s; the plan, at the timing speed, feeds every frame or a
    # stride of 2 or 4 (16, 11 or 7 frames), which at RECORDING_SLEEP_S need 56 s or more.
    # Each recording's share of the time holds a worker start and at least one of its frames,
    # never all of them.
    rubric = small_rubric(tmp_path, timing_frames=2, submission_seconds=80)
    _sleep_is_never_fast(rubric)
    names = ["rgbd_bag_0", "rgbd_bag_1", "rgbd_bag_2"]
    out = tmp_path / "out"
    p = grader("run", str(_slower_on_the_recordings(tmp_path / "sub")), "--out", str(out),
               "--rubric", str(rubric), "--bags", str(bags(tmp_path, names)))
    assert p.returncode == 0, p.stderr[-3000:]
    doc = results(out)
    extra = doc["extra_data"]
    smp = extra["sampling"]
    cut = smp["cut_by_budget"]
    assert cut, smp  # sampled or not (that depends on the load), the plan was too big
    for name in names:
        rec = extra["recordings"][name]
        fed = smp["frames"][name] if smp["sampled"] else list(range(rec["frames"]))
        # Each recording had its share of the time: it ran frames and lost only its last ones.
        assert rec["frames_run"] and rec["frames_run"] == fed[:len(rec["frames_run"])], rec
        assert rec["frames_run"] + rec.get("frames_cut_by_budget", []) == fed
        assert cut.get(name, []) == rec.get("frames_cut_by_budget", [])
    got = scores(doc)
    lag = next(t for t in doc["tests"] if "lag" in t["tags"])
    assert got["lag"] == 0.0, lag["output"]
    want = {"box_filter": 1, "voxel_grid": 1, "plane_removal": 3, "cylinder_f1": 5,
            "rgb_to_hsv": 1, "color_labels": 2, "stage_clouds": 0.5, "markers": 0.5}
    assert {k: got[k] for k in want} == pytest.approx(want), json.dumps(
        {t["tags"][1]: t["output"][:400] for t in doc["tests"] if t["score"] < t["max_score"]})
    assert "cut, not judged" in doc["output"]
    assert extra["run"]["restarts"] == 0  # moving on to the next recording is not a fault
    html = (out / "report.html").read_text("utf-8")
    assert 'id="budget-cut"' in html
    name, frames = next(iter(cut.items()))
    assert f"{name} frame" in html and ", ".join(map(str, frames)) in html


def test_the_plan_rests_on_the_cpu_measure_not_the_load() -> None:
    """The same node on an idle machine and under a 0.5-vCPU quota (twice the wall time, the
    rest waiting for a CPU): the same speed, so the same frames are judged."""
    def rec(wall_factor: float) -> RecordingRun:
        frames = [FrameRun(i, 0, True, seconds=c * wall_factor, cpu_seconds=c,
                           run_delay=c * (wall_factor - 1)) for i, c in enumerate([5.0, 5.2])]
        return RecordingRun("timing", frames, 2)

    idle, quota = timing_speed(rec(1.0)), timing_speed(rec(2.0))
    assert idle == quota == pytest.approx(5.1)
    totals = {"a": 10, "b": 4}
    assert plan_sample(idle, totals, {}, 40.0).frames == plan_sample(quota, totals, {}, 40.0).frames
    # The median of the timing runs is the frame's cost; threads are charged at most the clock.
    fast = RecordingRun("timing", [FrameRun(0, 0, True, 9.0, 0.5, costs=[0.5, 0.4, 0.9]),
                                   FrameRun(1, 0, True, 0.3, 1.2)], 2)
    assert timing_speed(fast) == pytest.approx((0.5 + 0.3) / 2)
    assert timing_speed(None) is None and timing_speed(RecordingRun("t", [], 2)) is None


def test_the_plan_counts_the_modelled_checks_as_the_lag_check_does() -> None:
    """A bytes-publishing node's setter checks are counted, not run: the plan still charges
    them (elements x the rubric's rate), so it judges the frames it did when they were run."""
    frames = [FrameRun(i, 0, True, seconds=0.3, cpu_seconds=0.3, checked=14_000_000)
              for i in range(3)]
    rec = RecordingRun("timing", frames, 3)
    assert timing_speed(rec) == pytest.approx(0.3)
    assert timing_speed(rec, 60e-9) == pytest.approx(0.3 + 0.84)


def test_a_hung_frame_is_no_speed_and_the_hang_bound_rests_on_the_node() -> None:
    """A timing frame stopped as a hang says how long the limit was, not how fast the node is:
    it is left out of the plan's speed, and a node that hung on every timing frame is planned
    as hung (the recordings' hang bound at the floor, not five times the limit)."""
    from grader.evidence import StudentError
    from grader.sampling import HANG_FLOOR_SECONDS, hang_seconds, hung_on_timing

    stuck = FrameRun(1, 0, False, seconds=120.0, error=StudentError("timeout", "did not finish"))
    mixed = RecordingRun("timing", [FrameRun(0, 0, True, 0.2, 0.2), stuck,
                                    FrameRun(2, 0, True, 0.3, 0.3), stuck], 4)
    assert timing_speed(mixed) == pytest.approx(0.25) and not hung_on_timing(mixed)
    every = RecordingRun("timing", [stuck], 4)
    assert timing_speed(every) is None and hung_on_timing(every)
    crashed = RecordingRun("timing", [FrameRun(0, 0, False, 0.1, 0.1,
                                               error=StudentError("exception", "boom"))], 4)
    assert not hung_on_timing(crashed) and not hung_on_timing(None)
    assert hang_seconds(0.25, 120.0) == HANG_FLOOR_SECONDS  # not the rubric's 120 s
    assert hang_seconds(10.0, 120.0) == 50.0  # five times a slow node's own time
    assert hang_seconds(None, 120.0) == HANG_FLOOR_SECONDS
    assert hang_seconds(0.25, 5.0) == 5.0  # a rubric's shorter limit holds


def test_a_node_that_hung_on_a_timing_frame_is_stopped_sooner_on_the_recordings() -> None:
    """The recordings' hang bound: five times the node's own time, at least 30 s; at least
    10 s for a node that hung on a timing frame (it has shown it can), whose every hang would
    otherwise hold its slot 30 s more; a node that hung on every one is planned as hung."""
    from grader.evidence import StudentError
    from grader.grade.limits import recordings_limits
    from grader.sampling import (
        HANG_FLOOR_SECONDS,
        HUNG_NODE_FLOOR_SECONDS,
        hang_floor,
        hang_seconds,
        hung_on_a_timing_frame,
    )
    from grader.sandbox.protocol import Limits

    stuck = FrameRun(1, 0, False, seconds=30.0, error=StudentError("timeout", "did not finish"))
    ok = FrameRun(0, 0, True, 0.25, 0.25)
    clean = RecordingRun("timing", [ok, FrameRun(1, 0, True, 0.3, 0.3)], 2)
    mixed = RecordingRun("timing", [ok, stuck], 2)
    every = RecordingRun("timing", [stuck], 2)
    crashed = RecordingRun("timing", [ok, FrameRun(1, 0, False, 0.1, 0.1,
                                                   error=StudentError("exception", "boom"))], 2)
    assert hung_on_a_timing_frame(mixed) and hung_on_a_timing_frame(every)
    assert not hung_on_a_timing_frame(clean) and not hung_on_a_timing_frame(crashed)
    assert not hung_on_a_timing_frame(None)
    assert hang_floor(mixed) == hang_floor(every) == HUNG_NODE_FLOOR_SECONDS
    assert hang_floor(clean) == hang_floor(crashed) == hang_floor(None) == HANG_FLOOR_SECONDS
    assert hang_seconds(0.25, 120.0, HUNG_NODE_FLOOR_SECONDS) == HUNG_NODE_FLOOR_SECONDS
    assert hang_seconds(4.0, 120.0, HUNG_NODE_FLOOR_SECONDS) == 20.0  # a slow node's own 5x

    lim = Limits(submission_seconds=600.0, callback_seconds=120.0, max_restarts=3)
    assert recordings_limits(lim, 400.0, [0.25], clean).callback_seconds == HANG_FLOOR_SECONDS
    assert recordings_limits(lim, 400.0, [0.25], crashed).callback_seconds == HANG_FLOOR_SECONDS
    hung = recordings_limits(lim, 400.0, [0.25], mixed)
    assert hung.callback_seconds == HUNG_NODE_FLOOR_SECONDS
    assert hung.max_restarts == 3 and hung.submission_seconds == 400.0  # charged as before
    planned_as_hung = recordings_limits(lim, 400.0, [], every)
    assert planned_as_hung.callback_seconds == HUNG_NODE_FLOOR_SECONDS
    assert planned_as_hung.max_restarts == 0
    assert planned_as_hung.submission_seconds == 2 * HUNG_NODE_FLOOR_SECONDS
    assert recordings_limits(lim, 400.0, [], None) == Limits(submission_seconds=400.0,
                                                             callback_seconds=120.0,
                                                             max_restarts=3)
