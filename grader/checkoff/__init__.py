"""The oral checkoff: a sheet of questions from the submission's own code, and the TA's record."""

from __future__ import annotations

from grader.errors import GraderError


class CheckoffError(GraderError):
    """The checkoff sheet or record cannot be made (missing results, bad record file)."""
