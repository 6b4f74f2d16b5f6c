"""Recordings: bag reading, cloud decoding, the truth format and synthetic scenes."""

from __future__ import annotations

from grader.errors import GraderError


class RecordingError(GraderError):
    """A recording cannot be read, or a cloud in it cannot be decoded."""
