"""The container's memory and CPU limits, read from this process's cgroup (v1 or v2)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MB = 1024 * 1024
# cgroup v1 writes "no limit" as the largest page-aligned signed 64-bit value; anything this
# big (an exabyte) is no limit.
_UNLIMITED = 1 << 60
# The grader's own process at its peak on the default recordings (the target of its memory
# work: 250 MB), with room for the interpreter's fragmentation: what a worker is never given.
GRADER_SHARE_MB = 320
# The worker's limit is on address space, which runs well above the memory it uses
# (libraries mapped, thread stacks, malloc arenas): bench/container.py saw VmPeak 350-440 MB
# against 170-260 MB anonymous. This much more address space than the memory left keeps a
# node within the container from a MemoryError; past the memory really left, the kernel's OOM
# killer ends the worker (its score is 1000), not the grader.
ADDRESS_SLACK_MB = 512
# Below this the grader itself cannot run a grade of the default recordings: a container
# this small gets a result that says which memory to choose, before grading starts.
GRADER_MINIMUM_MB = 512
# Memory to choose in the Autograder Settings when a grade did not fit. bench/container.py,
# installed layout at 768 MB / 0.5 CPU: the reference, a node publishing five full-size clouds
# as bytes and a slow node all complete, the container's anonymous memory at most 381 MB
# (grader under 140 MB, worker under 330 MB); twice the default leaves a node that needs more
# than that room.
RECOMMENDED_MB = 1536


@dataclass(frozen=True)
class ContainerLimits:
    """What this process may use: memory and CPUs, as its cgroup and affinity say.

    ``memory_bytes`` is None when no cgroup limit is below the machine's memory; ``cpus`` is the
    smallest of the CPU quota (``quota / period``), the cpuset and the affinity mask.
    """

    memory_bytes: int | None
    cpus: float
    machine_memory_bytes: int
    machine_cpus: int
    cgroup: str = "none"  # "v1", "v2", or "none" (no cgroup filesystem found)
    memory_dir: str | None = None  # the memory cgroup's folder (usage and OOM counters)
    memory_version: str | None = None  # "v1" or "v2": the layout of memory_dir
    sources: tuple[str, ...] = field(default_factory=tuple)  # where each limit was read

    @property
    def memory_mb(self) -> int | None:
        """The memory limit in MB (None: no limit below the machine's memory)."""
        return None if self.memory_bytes is None else self.memory_bytes // MB

    @property
    def available_mb(self) -> int:
        """The memory this container can use, limited or not, in MB."""
        return (self.memory_bytes or self.machine_memory_bytes) // MB

    def worker_memory_mb(self, wanted_mb: int) -> int:
        """The worker's memory limit: what the rubric asks, or what the container leaves.

        Args:
            wanted_mb: The rubric's ``limits.memory_mb``.

        Returns:
            ``wanted_mb``, or the container's memory less :data:`GRADER_SHARE_MB`, as address
            space (plus :data:`ADDRESS_SLACK_MB`), when that is smaller.
        """
        if self.memory_bytes is None:
            return wanted_mb
        return max(64, min(wanted_mb, self.memory_mb - GRADER_SHARE_MB + ADDRESS_SLACK_MB))

    def share(self, memory_mb: int, cpus: float) -> ContainerLimits:
        """These limits as one of several grades side by side sees them (a batch's job).

        The cgroup's counters (usage, peak, OOM kills) stay the whole container's: a kill
        there is still this grade's to explain.

        Args:
            memory_mb: The job's share of the memory.
            cpus: The job's share of the CPUs.

        Returns:
            The limits with the smaller of each.
        """
        mem = memory_mb * MB if self.memory_bytes is None else min(self.memory_bytes,
                                                                   memory_mb * MB)
        return dataclasses.replace(
            self, memory_bytes=mem, cpus=min(self.cpus, cpus),
            sources=(*self.sources, f"batch share: {memory_mb} MB, {cpus:g} CPU"))

    def too_small(self) -> bool:
        """Whether the container's memory is below what the grader itself needs."""
        return self.memory_bytes is not None and self.memory_mb < GRADER_MINIMUM_MB

    def wall_seconds(self, cpu_seconds: float) -> float:
        """Wall seconds that ``cpu_seconds`` of the grader's own (single-threaded) work take.

        The grader's work runs on one thread, so more than one CPU does not speed it up and
        half a CPU doubles it.

        Args:
            cpu_seconds: The work, measured on a free core.

        Returns:
            The wall time it needs here.
        """
        return cpu_seconds / min(1.0, max(self.cpus, 0.05))

    def usage_bytes(self) -> int | None:
        """The memory cgroup's usage now (None: not readable)."""
        if self.memory_dir is None:
            return None
        name = "memory.usage_in_bytes" if self.memory_version == "v1" else "memory.current"
        return _read_int(Path(self.memory_dir) / name)

    def peak_bytes(self) -> int | None:
        """The memory cgroup's peak usage (v1's max_usage_in_bytes, v2's memory.peak)."""
        if self.memory_dir is None:
            return None
        name = "memory.max_usage_in_bytes" if self.memory_version == "v1" else "memory.peak"
        return _read_int(Path(self.memory_dir) / name)

    def oom_kills(self) -> int | None:
        """How many processes the kernel's OOM killer has killed in this cgroup so far."""
        if self.memory_dir is None:
            return None
        name = "memory.oom_control" if self.memory_version == "v1" else "memory.events"
        try:
            text = (Path(self.memory_dir) / name).read_text()
        except OSError:
            return None
        for line in text.splitlines():
            key, _, value = line.partition(" ")
            if key == "oom_kill":
                try:
                    return int(value)
                except ValueError:
                    return None
        return None

    def describe(self) -> str:
        """One line for the report and results: "768 MB, 0.5 CPU (cgroup v1)"."""
        mem = (f"{self.memory_mb} MB" if self.memory_bytes is not None
               else f"no memory limit ({self.machine_memory_bytes // MB} MB machine)")
        return f"{mem}, {self.cpus:g} CPU (cgroup {self.cgroup})"

    def to_dict(self) -> dict[str, Any]:
        """The limits as results.json's ``extra_data.container`` holds them."""
        return {"memory_mb": self.memory_mb, "cpus": round(self.cpus, 3),
                "machine_memory_mb": self.machine_memory_bytes // MB,
                "machine_cpus": self.machine_cpus, "cgroup": self.cgroup,
                "sources": list(self.sources)}


def read_limits(root: Path | str = "/", affinity: int | None = None) -> ContainerLimits:
    """Read this process's container limits from ``/proc/self`` and its cgroup filesystem.

    The process's groups come from ``/proc/self/cgroup``, where their hierarchies are mounted
    from ``/proc/self/mountinfo``; a limit set on a parent group holds for its children, so the
    smallest limit from the process's group up to its mount's root is the one in force.

    Args:
        root: The filesystem root the ``/proc`` and ``/sys`` paths are read under (``/``; a
            folder laid out the same way in tests).
        affinity: CPUs in the affinity mask; None reads ``os.sched_getaffinity`` (when
            ``root`` is ``/``) or counts the machine's CPUs.

    Returns:
        The limits; with no cgroup filesystem, the machine's memory and CPUs.
    """
    root = Path(root)
    machine_mem = _meminfo_total(root) or _UNLIMITED
    machine_cpus = _machine_cpus(root)
    if affinity is None:
        affinity = len(os.sched_getaffinity(0)) if str(root) == "/" and hasattr(
            os, "sched_getaffinity") else machine_cpus
    groups = _proc_groups(root)
    mounts = _cgroup_mounts(root)
    sources: list[str] = []
    cpus = float(min(machine_cpus, affinity))
    if affinity < machine_cpus:
        sources.append(f"affinity: {affinity} CPU(s)")
    versions: set[str] = set()

    # The v2 hierarchy, when the process has a group there and no v1 controller claims it.
    v2 = next((m for m in mounts if m.fstype == "cgroup2"), None)
    v1 = {c: m for m in mounts if m.fstype == "cgroup" for c in m.controllers}
    mem, mem_dir, mem_version = _memory_limit(groups, v1, v2, sources, versions)
    cpus = _cpu_quota(groups, v1, v2, cpus, sources, versions)
    cpus = _cpuset(groups, v1, v2, cpus, sources)
    if mem is not None and mem >= machine_mem:
        mem = None  # a limit above the machine's memory limits nothing
    return ContainerLimits(
        memory_bytes=mem, cpus=cpus, machine_memory_bytes=machine_mem,
        machine_cpus=machine_cpus,
        cgroup="+".join(sorted(versions)) if versions else "none",
        memory_dir=str(mem_dir) if mem_dir is not None else None, memory_version=mem_version,
        sources=tuple(sources))


def _memory_limit(groups: dict[str, str], v1: dict[str, _Mount], v2: _Mount | None, sources: list[str],
                  versions: set[str]) -> tuple[int | None, Path | None, str | None]:
    """The memory limit in force (v1's controller, else v2's), its group folder and version."""
    if "memory" in v1 and "memory" in groups:
        d = v1["memory"].group_dir(groups["memory"])
        limit = _smallest(d, v1["memory"].point, lambda p: _read_int(p / "memory.limit_in_bytes"))
        versions.add("v1")
        if limit is not None:
            sources.append(f"memory: {d}/memory.limit_in_bytes (or a parent's)")
        return limit, d, "v1"
    if v2 is not None and "" in groups:
        d = v2.group_dir(groups[""])
        limit = _smallest(d, v2.point, lambda p: _read_max(p / "memory.max"))
        versions.add("v2")
        if limit is not None:
            sources.append(f"memory: {d}/memory.max (or a parent's)")
        return limit, d, "v2"
    return None, None, None


def _cpu_quota(groups: dict[str, str], v1: dict[str, _Mount], v2: _Mount | None, cpus: float,
               sources: list[str], versions: set[str]) -> float:
    """``cpus``, lowered to the CPU quota in force (v1's controller, else v2's)."""
    if "cpu" in v1 and "cpu" in groups:
        d = v1["cpu"].group_dir(groups["cpu"])
        quota = _smallest(d, v1["cpu"].point, _v1_quota)
        versions.add("v1")
        if quota is not None and quota < cpus:
            sources.append(f"cpu: {d}/cpu.cfs_quota_us / cpu.cfs_period_us (or a parent's)")
            return quota
    elif v2 is not None and "" in groups:
        d = v2.group_dir(groups[""])
        quota = _smallest(d, v2.point, _v2_quota)
        versions.add("v2")
        if quota is not None and quota < cpus:
            sources.append(f"cpu: {d}/cpu.max (or a parent's)")
            return quota
    return cpus


def _cpuset(groups: dict[str, str], v1: dict[str, _Mount], v2: _Mount | None, cpus: float,
            sources: list[str]) -> float:
    """``cpus``, lowered to the CPUs of the cpuset in force."""
    cpuset = None
    if "cpuset" in v1 and "cpuset" in groups:
        d = v1["cpuset"].group_dir(groups["cpuset"])
        cpuset = _cpu_count(d / "cpuset.effective_cpus") or _cpu_count(d / "cpuset.cpus")
        where = f"{d}/cpuset.cpus"
    elif v2 is not None and "" in groups:
        d = v2.group_dir(groups[""])
        cpuset = _cpu_count(d / "cpuset.cpus.effective")
        where = f"{d}/cpuset.cpus.effective"
    if cpuset is not None and cpuset < cpus:
        sources.append(f"cpuset: {where}")
        return float(cpuset)
    return cpus


# -- parsing ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Mount:
    fstype: str  # "cgroup" (v1) or "cgroup2"
    root: str  # the group the mount shows at its mount point
    point: Path  # where it is mounted (under the root read from)
    controllers: tuple[str, ...]  # v1: the controllers of this hierarchy

    def group_dir(self, group: str) -> Path:
        """The folder of ``group`` (a path as /proc/self/cgroup gives it) in this mount."""
        if self.root == "/":
            rel = group
        elif group == self.root or group.startswith(self.root.rstrip("/") + "/"):
            rel = group[len(self.root.rstrip("/")):]
        else:
            # A cgroup namespace shows the process's group as "/", the mount's root as its own
            # group: the mount point is the group.
            rel = "/"
        d = self.point / rel.lstrip("/")
        return d if d.is_dir() else self.point


def _unescape(field_text: str) -> str:
    # mountinfo escapes space, tab, newline and backslash as octal (\040).
    out, i = [], 0
    while i < len(field_text):
        if field_text[i] == "\\" and field_text[i + 1:i + 4].isdigit():
            out.append(chr(int(field_text[i + 1:i + 4], 8)))
            i += 4
        else:
            out.append(field_text[i])
            i += 1
    return "".join(out)


def _cgroup_mounts(root: Path) -> list[_Mount]:
    """The cgroup filesystems in ``/proc/self/mountinfo``."""
    try:
        text = (root / "proc/self/mountinfo").read_text()
    except OSError:
        return []
    mounts = []
    for line in text.splitlines():
        parts = line.split()
        if "-" not in parts:
            continue
        sep = parts.index("-")
        if sep < 5 or len(parts) < sep + 3:
            continue
        fstype = parts[sep + 1]
        if fstype not in ("cgroup", "cgroup2"):
            continue
        point = root / _unescape(parts[4]).lstrip("/")
        opts = parts[sep + 3].split(",") + parts[5].split(",")
        known = ("memory", "cpu", "cpuset", "cpuacct")
        controllers = tuple(o for o in opts if o in known) if fstype == "cgroup" else ()
        mounts.append(_Mount(fstype, _unescape(parts[3]), point, controllers))
    return mounts


def _proc_groups(root: Path) -> dict[str, str]:
    """Controller -> group path from ``/proc/self/cgroup`` (v2's unified group under "")."""
    try:
        text = (root / "proc/self/cgroup").read_text()
    except OSError:
        return {}
    groups: dict[str, str] = {}
    for line in text.splitlines():
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        hier, ctrls, path = parts
        if hier == "0" and ctrls == "":
            groups[""] = path
        for c in ctrls.split(","):
            if c:
                groups[c] = path
    return groups


def _smallest(start: Path, top: Path, read: Any) -> Any:
    """The smallest value ``read`` gives from ``start`` up to ``top`` (None: none set)."""
    best = None
    d = start
    while True:
        v = read(d)
        if v is not None and (best is None or v < best):
            best = v
        if d == top or top not in d.parents:
            break
        d = d.parent
    return best


def _read_int(path: Path) -> int | None:
    try:
        v = int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return None if v < 0 or v >= _UNLIMITED else v


def _read_max(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return None if text == "max" else _read_int(path)


def _v1_quota(d: Path) -> float | None:
    try:
        quota = int((d / "cpu.cfs_quota_us").read_text())
        period = int((d / "cpu.cfs_period_us").read_text())
    except (OSError, ValueError):
        return None
    return quota / period if quota > 0 and period > 0 else None


def _v2_quota(d: Path) -> float | None:
    try:
        quota, period = (d / "cpu.max").read_text().split()
    except (OSError, ValueError):
        return None
    if quota == "max":
        return None
    try:
        q, p = int(quota), int(period)
    except ValueError:
        return None
    return q / p if q > 0 and p > 0 else None


def _cpu_count(path: Path) -> int | None:
    """CPUs in a list such as ``0-3,8,10-11`` (None: unreadable or empty)."""
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    n = 0
    for part in filter(None, text.split(",")):
        lo, _, hi = part.partition("-")
        try:
            n += int(hi or lo) - int(lo) + 1
        except ValueError:
            return None
    return n or None


def _meminfo_total(root: Path) -> int | None:
    try:
        for line in (root / "proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _machine_cpus(root: Path) -> int:
    n = _cpu_count(root / "sys/devices/system/cpu/online")
    return n or os.cpu_count() or 1


# -- a node that needs more memory than the container leaves it -------------------------------


def memory_failures(evidence: Any, limits: ContainerLimits, worker_mb: int,
                    oom_kills_before: int | None) -> list[dict[str, Any]]:
    """Mark the frames and probes a node lost to the container's memory; the TA's review item.

    A frame that ran out of memory (a ``MemoryError`` under the worker's address-space limit,
    or the kernel's OOM killer) in a container whose memory is below what the rubric gives the
    worker is still lost (charged as any failed frame), and its error says so: "the container
    has N MB". The TA is told to raise the limit and regrade.

    Args:
        evidence: The run's ``RunEvidence`` (errors are amended in place).
        limits: The container's limits.
        worker_mb: The worker's memory limit as set.
        oom_kills_before: The cgroup's OOM-kill count before the node ran (None: unknown).

    Returns:
        The review items (none when nothing ran out of memory in a limited container).
    """
    if evidence is None or limits.memory_bytes is None:
        return []
    after = limits.oom_kills()
    killed = oom_kills_before is not None and after is not None and after > oom_kills_before
    line = f"the container has {limits.memory_mb} MB"
    lost: list[str] = []
    for name, rec in sorted(evidence.recordings.items()):
        for fr in rec.frames:
            err = fr.error
            if not fr.ok and err is not None and err.kind == "memory" and line not in err.message:
                err.message = f"{err.message}; {line}"
                if killed and "SIGKILL" in err.message:
                    err.message += " (the kernel's OOM killer ended the worker)"
                lost.append(f"{name}#{fr.index}")
    for name, probe in sorted(evidence.probes.items()):
        err = probe.error
        if not probe.ok and err is not None and err.kind == "memory" and line not in err.message:
            err.message = f"{err.message}; {line}"
            lost.append(f"probe {name}")
    if not lost:
        return []
    shown = ", ".join(lost[:8]) + (f" and {len(lost) - 8} more" if len(lost) > 8 else "")
    return [{"item": "container", "kind": "container-memory",
             "why": (f"{len(lost)} frame(s) or probe(s) ran out of memory ({shown}): "
                     f"{line} ({limits.cpus:g} CPU), of which the node's worker had "
                     f"{worker_mb} MB. Raise the memory in the assignment's Autograder Settings "
                     f"(at least {RECOMMENDED_MB} MB) and regrade.")}]
