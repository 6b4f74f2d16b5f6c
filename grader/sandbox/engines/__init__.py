"""The ROS engines a worker can run a node on: the stand-in (default) or real rclpy (Jazzy).

This module is the parent's side: which engines exist, whether real rclpy is installed, and
the environment and read-only paths the worker needs for it. It never imports rclpy itself
(the worker's adapter, ``engines.rclpy_real``, does, inside the sandbox).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import sys
from pathlib import Path

from grader.sandbox import SandboxError

ENGINES = ("standin", "rclpy")
DEFAULT_ENGINE = "standin"
INSTALL_HINT = 'pip install -e ".[ros]"'
# The distribution that carries the real `rclpy` package (pulled in by ros-jazzy-rclpy).
_RCLPY_DIST = "ros-rclpy"


class EngineError(SandboxError):
    """An engine name is unknown, or the engine asked for is not installed."""


def check_engine(name: str) -> str:
    """Validate an engine name and, for real rclpy, that it is installed.

    Args:
        name: ``"standin"`` or ``"rclpy"``.

    Returns:
        The name.

    Raises:
        EngineError: The name is unknown, or ``rclpy`` is asked for without the ``ros`` extra
            (the message says how to install it).
    """
    if name not in ENGINES:
        raise EngineError(f"unknown engine {name!r}: choose one of {', '.join(ENGINES)}")
    if name == "rclpy":
        why = rclpy_missing()
        if why:
            raise EngineError(f"--engine rclpy needs ROS 2 Jazzy's rclpy, which is not "
                              f"installed here ({why}); install it with: {INSTALL_HINT}")
    return name


def rclpy_missing() -> str | None:
    """Return why real rclpy cannot run here, or None when it can."""
    try:
        dist = importlib.metadata.distribution(_RCLPY_DIST)
    except importlib.metadata.PackageNotFoundError:
        return f"no {_RCLPY_DIST} distribution"
    pkg = Path(str(dist.locate_file("rclpy")))
    if not any(pkg.glob("_rclpy_pybind11*.so")):
        return f"{pkg} has no compiled _rclpy_pybind11 module"
    if not (_prefix() / "lib" / "librcl.so").exists():
        return f"{_prefix() / 'lib'} has no librcl.so"
    return None


def rclpy_version() -> str | None:
    """The installed ros-jazzy-rclpy version, or None."""
    try:
        return importlib.metadata.version("ros-jazzy-rclpy")
    except importlib.metadata.PackageNotFoundError:
        return None


def _prefix() -> Path:
    # The ROS wheels put their shared libraries and ament index under the venv's prefix.
    return Path(sys.prefix)


def _site_libs() -> list[Path]:
    try:
        dist = importlib.metadata.distribution(_RCLPY_DIST)
    except importlib.metadata.PackageNotFoundError:
        return []
    site = Path(str(dist.locate_file("")))
    return sorted(p for p in site.glob("ros_*.libs") if p.is_dir())


def read_only_binds(engine: str) -> list[Path]:
    """Every path outside the interpreter's own tree the worker must read for ``engine``.

    Args:
        engine: The engine name.

    Returns:
        The folders (shared libraries, the ament index, the wheels' bundled libraries); empty
        for the stand-in, which lives inside the grader package.
    """
    if engine != "rclpy":
        return []
    prefix = _prefix()
    return [p for p in (prefix / "lib", prefix / "share", *_site_libs()) if p.exists()]


def worker_env(engine: str, distro: str, key: str) -> dict[str, str]:
    """The environment variables the worker starts with for ``engine``.

    Args:
        engine: The engine name.
        distro: The rubric's ROS distribution (``humble`` or ``jazzy``); Humble checks every
            field assignment, which Jazzy does only with ``ROS_PYTHON_CHECK_FIELDS=1``.
        key: Something unique to the job (its folder), for a private ROS domain id.

    Returns:
        The variables to add (none for the stand-in except the bootstrap guard).
    """
    # The ROS wheels' .pth re-executes every interpreter of the venv to set LD_LIBRARY_PATH;
    # the worker's environment is set here instead, so it starts once and the same way.
    env = {"_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1"}
    if engine != "rclpy":
        return env
    domain = int(hashlib.sha256(key.encode()).hexdigest(), 16) % 100 + 1
    env.update({
        "LD_LIBRARY_PATH": ":".join(str(p) for p in read_only_binds(engine)
                                    if p.name != "share"),
        "AMENT_PREFIX_PATH": str(_prefix()),
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        # No shared-memory transport (no /dev/shm in the sandbox), and never a DDS profile
        # file from the current folder, which is the student's workspace.
        "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
        "SKIP_DEFAULT_XML": "1",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    })
    if distro == "humble":
        env["ROS_PYTHON_CHECK_FIELDS"] = "1"
    return env
