"""The root of the grader's error classes."""

from __future__ import annotations


class GraderError(Exception):
    """Base class of every error the grader raises on purpose.

    Each package has one subclass (``RecordingError``, ``IntakeError``, ``ScanError``,
    ``SandboxError``, ...). Anything that is *not* a ``GraderError`` escaping the harness is a
    grader fault.
    """
