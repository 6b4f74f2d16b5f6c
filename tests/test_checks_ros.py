"""Stage-cloud and marker checks."""

from __future__ import annotations

import numpy as np
from evidence_factory import context, cylinder_marker, frame_run, frame_truth, published

from grader.checks.ros_integration import check_markers, check_stage_clouds, marker_axis


def test_well_formed_cloud_in_input_frame_passes():
    pts = np.random.default_rng(0).uniform(-1, 1, (100, 3))
    res = check_stage_clouds(context([frame_run(0, [published("s0", pts)])], [frame_truth(0)]), {})
    assert res.score == 0.5


def test_bad_length_and_wrong_frame_fail_with_the_reason():
    pts = np.zeros((10, 3))
    bad = published("s0", pts, data_len=100)
    res = check_stage_clouds(context([frame_run(0, [bad])], [frame_truth(0)]), {})
    assert res.score == 0.0 and "row_step * height" in res.output
    other = published("s1", pts, frame_id="map")
    res = check_stage_clouds(context([frame_run(0, [other])], [frame_truth(0)]), {})
    assert res.score == 0.0 and "frame_id" in res.output


def test_overlapping_fields_fail():
    pc = published("s0", np.zeros((4, 3)))
    pc.fields[3]["offset"] = 8
    res = check_stage_clouds(context([frame_run(0, [pc])], [frame_truth(0)]), {})
    assert res.score == 0.0 and "overlap" in res.output


def test_marker_axis():
    assert np.allclose(marker_axis((0, 0, 0, 1)), [0, 0, 1])
    assert abs(marker_axis((0.7071, 0, 0, 0.7071))[1]) > 0.99


def test_upright_markers_pass_identity_fails_with_hint():
    up = [frame_run(0, markers=[cylinder_marker(0.1, 0.1, 1.2)])]
    assert check_markers(context(up, [frame_truth(0)]), {}).score == 0.5
    flat = [frame_run(0, markers=[cylinder_marker(0.1, 0.1, 1.2, q=(0, 0, 0, 1))])]
    res = check_markers(context(flat, [frame_truth(0)]), {})
    assert res.score == 0.0 and "identity orientation" in res.output


def test_no_markers_scores_zero():
    res = check_markers(context([frame_run(0)], [frame_truth(0)]), {})
    assert res.score == 0.0 and "No CYLINDER markers" in res.output


def test_markers_at_nan_positions_are_not_credited():
    bad = [frame_run(0, markers=[cylinder_marker(float("nan"), 0.1, 1.2)])]
    assert check_markers(context(bad, [frame_truth(0)]), {}).score == 0.0
