"""What every step of one grade shares: the options, the grade's folder, progress, engine, container, clock."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from grader.container import read_limits

if TYPE_CHECKING:
    from grader.options import GradeOptions
    from grader.progress import Progress
    from grader.rubric import Rubric


@dataclass
class Setting:
    """One grade's shared setting: read by every step, changed by none but ``seconds``.

    ``engine`` is the ROS engine both the student and the reference run on (timing compares
    like with like); ``container`` the container's memory and CPUs (its cgroup), from which the
    worker's memory limit comes; ``seconds`` what each step took (``extra_data.seconds``).
    """

    opts: GradeOptions
    tmp: Path
    progress: Progress
    engine: str
    ros_distro: str
    container: Any  # grader.container.ContainerLimits
    seconds: dict[str, float] = field(default_factory=dict)

    @classmethod
    def of(cls, opts: GradeOptions, tmp: Path, progress: Progress) -> Setting:
        """The setting of a grade run with ``opts`` in the temporary folder ``tmp``.

        Args:
            opts: The options (the engine and container, when not given, from the rubric and
                the cgroup).
            tmp: The grade's temporary folder.
            progress: Where the steps say what they do.

        Returns:
            The setting, its clock at zero.
        """
        rubric = opts.rubric
        engine = getattr(opts, "engine", None) or getattr(rubric, "engine", "standin")
        return cls(opts, tmp, progress, engine, str(getattr(rubric, "ros", "humble")),
                   getattr(opts, "container", None) or read_limits())

    @property
    def rubric(self) -> Rubric:
        """The rubric graded on."""
        return self.opts.rubric

    def timed(self, key: str, t0: float) -> None:
        """Add the seconds since ``t0`` (``time.monotonic``) to ``seconds[key]``."""
        self.seconds[key] = round(self.seconds.get(key, 0.0) + time.monotonic() - t0, 4)
