"""A node too slow for every frame runs an even sample; only the lag check charges slowness."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from graderun import REFERENCE, bags, grader, results, scores, small_rubric

from grader.sampling import plan_sample, sample_positions

SLEEP_S = 3.0  # per callback: three clouds' worth of time at --rate 0.5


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
    tiny = plan_sample(100.0, totals, {"a": 2.0}, 1.0)  # nothing fits: two frames each, no fewer
    assert all(len(v) == 2 for v in tiny.frames.values())
    doc = tiny.to_dict()
    assert doc["sampled"] and set(doc["seconds"]) == {"per_frame", "estimate", "budget"}


def _sleepy(dest: Path) -> Path:
    """The reference, sleeping SLEEP_S in every callback: correct, and far too slow."""
    text = REFERENCE.read_text("utf-8")
    start = "        frame_id = msg.header.frame_id\n"
    assert start in text and "import math\n" in text
    text = text.replace("import math\n", "import math\nimport time\n", 1)
    text = text.replace(start, f"        time.sleep({SLEEP_S})\n" + start, 1)
    dest.mkdir(parents=True)
    (dest / "cylinder_node.py").write_text(text, "utf-8")
    return dest


# A whole grade whose node sleeps through its budget (about 45 s): slow, run in CI.
@pytest.mark.slow
def test_a_slow_correct_node_is_sampled_and_loses_only_the_lag_point(tmp_path: Path) -> None:
    # A budget of 45 s: the two timing frames take a third at most, and what is left cannot
    # hold the 16 recorded frames at the node's measured speed (>= 3 s each): a sample runs.
    rubric = small_rubric(tmp_path, timing_frames=2, submission_seconds=45)
    doc = yaml.safe_load(rubric.read_text())
    # A sleep does not stretch with the machine's load as the reference's work does: judge the
    # lag on raw times (no machine is 400x slower than the reference's budgeted median).
    doc["timing"]["reference_nominal_seconds"] = 60.0
    rubric.write_text(yaml.safe_dump(doc, sort_keys=False))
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
