"""Checks: one module per rubric category, each scoring validated run evidence."""

from __future__ import annotations

from grader.errors import GraderError


class CheckError(GraderError):
    """A check could not be computed (a grader fault, never the student's)."""
