"""The sandbox: a worker process that runs a student's node against the ROS 2 stand-in."""

from __future__ import annotations

from grader.errors import GraderError


class SandboxError(GraderError):
    """A student's node cannot be run, or the worker's output cannot be read."""
