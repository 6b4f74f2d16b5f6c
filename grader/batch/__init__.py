"""Grading a whole class: inputs, child runs, resumption, gradebook, class index, similarity."""

from __future__ import annotations

from grader.errors import GraderError


class BatchError(GraderError):
    """A batch cannot start or its inputs cannot be read (bad INPUT, roster or manifest)."""


__all__ = ["BatchError"]
