"""The static scan of a submission for banned libraries (rules are data: the rubric's scan.yaml)."""

from __future__ import annotations

from grader.errors import GraderError


class ScanError(GraderError):
    """The scan could not run: a bad rules file or an unreadable submission folder."""


__all__ = ["ScanError"]
