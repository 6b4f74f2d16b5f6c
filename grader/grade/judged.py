"""Which frames the checks judge: those run, less those the budget cut and those the node skipped."""

from __future__ import annotations

import dataclasses

from grader.grade.recordings import GradedRecording
from grader.grade.student_run import StudentRun
from grader.recordings.decoded import RecordingTruth


def skipped_frames(run: StudentRun, recordings: dict[str, GradedRecording],
                   ) -> dict[str, list[int]]:
    """Per recording, the frames the node skipped to keep up (``FrameRun.skipped``).

    This is where skipping is decided to be a throughput matter: the lag check alone charges
    it (playback counts a skipped cloud as not answered), and the other checks do not judge
    these frames. A skip is a frame whose callback returned normally with nothing published
    that the node answered when fed again after a pause; a frame it answers with nothing
    however it comes, or one that raised, stays judged and charged. A node that never
    publishes has no skipped frame (it is not asked twice).

    Args:
        run: The student's run.
        recordings: The recordings graded on.

    Returns:
        The skipped frames' indices, for the recordings with any.
    """
    if run.evidence is None:
        return {}
    out = {}
    for name in recordings:
        rec = run.evidence.recordings.get(name)
        picked = [f.index for f in rec.frames if f.skipped] if rec is not None else []
        if picked:
            out[name] = picked
    return out


def graded_truths(run: StudentRun, recordings: dict[str, GradedRecording],
                  ) -> dict[str, RecordingTruth]:
    """The recordings' truth as judged: the frames run (all, or the sample when the node was
    sampled) less those the budget cut and those the node skipped to keep up.

    Args:
        run: The student's run.
        recordings: The recordings graded on.

    Returns:
        Each recording's truth with the frames judged.
    """
    out = {}
    skipped = skipped_frames(run, recordings)
    for name, rec in recordings.items():
        picks = run.sampling.frames.get(name) if run.sampling else None
        cut = set(run.budget_cut.get(name, ())) | set(skipped.get(name, ()))
        rt = rec.truth
        if picks is not None or cut:
            # A truth frame's index is its position in the recording, as the sample's are.
            fed = set(picks) if picks is not None else {f.index for f in rt.frames}
            rt = dataclasses.replace(rt, frames=[f for f in rt.frames
                                                 if f.index in fed and f.index not in cut])
        out[name] = rt
    return out
