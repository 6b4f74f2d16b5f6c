"""Intake: a submission (zip, folder, .py file, git commit) becomes a workspace; the node is found."""

from __future__ import annotations

from grader.errors import GraderError


class IntakeError(GraderError):
    """A submission cannot be turned into a workspace (unsafe, too big, unreadable, bad rev)."""


# Imported after IntakeError so the submodules can import it from here.
from grader.intake.entries import IntakeLimits  # noqa: E402
from grader.intake.locate import Located, locate  # noqa: E402
from grader.intake.workspace import Workspace, open_submission  # noqa: E402

__all__ = [
    "IntakeError",
    "IntakeLimits",
    "Located",
    "Workspace",
    "locate",
    "open_submission",
]
