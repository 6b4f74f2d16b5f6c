"""Pictures of frames: the camera's view with the truth and the student's answer drawn on it."""

from __future__ import annotations

from grader.errors import GraderError


class PictureError(GraderError):
    """A frame cannot be pictured."""
