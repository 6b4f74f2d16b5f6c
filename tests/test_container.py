"""Reading the container's limits: cgroup v1 and v2 trees laid out as the kernel lays them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from grader.container import ADDRESS_SLACK_MB, GRADER_SHARE_MB, MB, ContainerLimits, read_limits

MEMINFO = "MemTotal:       24683768 kB\nMemFree:        1000000 kB\n"
V1_NOLIMIT = "9223372036854771712"


def _write(root: Path, rel: str, text: str) -> None:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)


def _machine(root: Path, cpus: str = "0-1") -> None:
    _write(root, "proc/meminfo", MEMINFO)
    _write(root, "sys/devices/system/cpu/online", cpus + "\n")


V1_MOUNTS = """\
22 1 0:21 / /sys rw,nosuid,nodev,noexec,relatime shared:7 - sysfs sysfs rw
32 22 0:29 / /sys/fs/cgroup rw,relatime - tmpfs tmpfs rw,mode=755
33 32 0:30 / /sys/fs/cgroup/cpu,cpuacct rw,nosuid,nodev,noexec,relatime shared:9 - cgroup cgroup rw,cpu,cpuacct
35 32 0:32 / /sys/fs/cgroup/cpuset rw,relatime - cgroup cgroup rw,cpuset
36 32 0:33 / /sys/fs/cgroup/memory rw,relatime - cgroup cgroup rw,memory
42 32 0:39 / /sys/fs/cgroup/unified rw,relatime - cgroup2 cgroup2 rw
"""
V1_GROUPS = """\
12:memory:/docker/abc
5:cpuset:/docker/abc
3:cpu,cpuacct:/docker/abc
1:name=systemd:/docker/abc
0::/docker/abc
"""


def _v1_tree(root: Path, mem: str, quota: str, period: str = "100000",
             cpuset: str = "0-1") -> Path:
    _machine(root)
    _write(root, "proc/self/mountinfo", V1_MOUNTS)
    _write(root, "proc/self/cgroup", V1_GROUPS)
    cg = root / "sys/fs/cgroup"
    _write(cg, "memory/memory.limit_in_bytes", V1_NOLIMIT + "\n")
    _write(cg, "memory/docker/memory.limit_in_bytes", V1_NOLIMIT + "\n")
    _write(cg, "memory/docker/abc/memory.limit_in_bytes", mem + "\n")
    _write(cg, "memory/docker/abc/memory.usage_in_bytes", "123456789\n")
    _write(cg, "memory/docker/abc/memory.oom_control",
           "oom_kill_disable 0\nunder_oom 0\noom_kill 2\n")
    _write(cg, "cpu,cpuacct/cpu.cfs_quota_us", "-1\n")
    _write(cg, "cpu,cpuacct/cpu.cfs_period_us", "100000\n")
    _write(cg, "cpu,cpuacct/docker/abc/cpu.cfs_quota_us", quota + "\n")
    _write(cg, "cpu,cpuacct/docker/abc/cpu.cfs_period_us", period + "\n")
    _write(cg, "cpuset/docker/abc/cpuset.cpus", cpuset + "\n")
    _write(cg, "cpuset/docker/abc/cpuset.effective_cpus", cpuset + "\n")
    return cg


def test_v1_gradescope_default(tmp_path: Path) -> None:
    """Docker on cgroup v1 with Gradescope's default: 768 MB and half a CPU."""
    _v1_tree(tmp_path, str(768 * MB), "50000")
    lim = read_limits(tmp_path, affinity=2)
    assert lim.cgroup == "v1"
    assert lim.memory_mb == 768
    assert lim.cpus == pytest.approx(0.5)
    assert lim.machine_cpus == 2
    assert lim.machine_memory_bytes == 24683768 * 1024
    assert lim.usage_bytes() == 123456789
    assert lim.oom_kills() == 2
    assert lim.worker_memory_mb(3072) == 768 - GRADER_SHARE_MB + ADDRESS_SLACK_MB
    assert lim.worker_memory_mb(512) == 512
    assert lim.wall_seconds(90) == pytest.approx(180)
    assert lim.describe() == "768 MB, 0.5 CPU (cgroup v1)"


def test_v1_no_limits(tmp_path: Path) -> None:
    """No quota and the "no limit" value: the machine's memory and CPUs, nothing capped."""
    _v1_tree(tmp_path, V1_NOLIMIT, "-1")
    lim = read_limits(tmp_path, affinity=2)
    assert lim.memory_bytes is None
    assert lim.cpus == 2
    assert lim.available_mb == 24683768 // 1024
    assert lim.worker_memory_mb(3072) == 3072
    assert lim.wall_seconds(90) == pytest.approx(90)  # one thread: a second CPU adds nothing


def test_v1_parent_limit_holds(tmp_path: Path) -> None:
    """A limit on a parent group holds for the child, whose own says no limit."""
    cg = _v1_tree(tmp_path, V1_NOLIMIT, "-1")
    (cg / "memory/docker/memory.limit_in_bytes").write_text(str(2048 * MB))
    (cg / "cpu,cpuacct/cpu.cfs_quota_us").write_text("150000")
    lim = read_limits(tmp_path, affinity=2)
    assert lim.memory_mb == 2048
    assert lim.cpus == pytest.approx(1.5)


def test_v1_cpuset_and_affinity(tmp_path: Path) -> None:
    """The fewest CPUs wins: a cpuset of one CPU, or an affinity mask of one."""
    _v1_tree(tmp_path, V1_NOLIMIT, "-1", cpuset="1")
    assert read_limits(tmp_path, affinity=2).cpus == 1
    _v1_tree(tmp_path, V1_NOLIMIT, "300000", cpuset="0-3,6")
    _write(tmp_path, "sys/devices/system/cpu/online", "0-7\n")
    assert read_limits(tmp_path, affinity=8).cpus == 3
    assert read_limits(tmp_path, affinity=2).cpus == 2


def test_v1_limit_above_the_machine_is_none(tmp_path: Path) -> None:
    _v1_tree(tmp_path, str(64 * 1024 * MB), "-1")
    assert read_limits(tmp_path, affinity=2).memory_bytes is None


V2_MOUNTS = """\
29 23 0:26 / /sys/fs/cgroup rw,nosuid,nodev,noexec,relatime - cgroup2 cgroup2 rw,nsdelegate
"""


def _v2_tree(root: Path, group: str, mem: str, cpu: str) -> Path:
    _machine(root)
    _write(root, "proc/self/mountinfo", V2_MOUNTS)
    _write(root, "proc/self/cgroup", f"0::{group}\n")
    cg = root / "sys/fs/cgroup"
    _write(cg, "cgroup.controllers", "cpuset cpu io memory pids\n")
    d = cg / group.lstrip("/")
    _write(d, "memory.max", mem + "\n")
    _write(d, "memory.current", "52428800\n")
    _write(d, "memory.events", "low 0\nhigh 0\nmax 4\noom 1\noom_kill 1\n")
    _write(d, "cpu.max", cpu + "\n")
    _write(d, "cpuset.cpus.effective", "0-1\n")
    return cg


def test_v2_gradescope_default(tmp_path: Path) -> None:
    _v2_tree(tmp_path, "/system.slice/docker-abc.scope", str(768 * MB), "50000 100000")
    lim = read_limits(tmp_path, affinity=2)
    assert lim.cgroup == "v2"
    assert lim.memory_mb == 768
    assert lim.cpus == pytest.approx(0.5)
    assert lim.usage_bytes() == 52428800
    assert lim.oom_kills() == 1
    assert lim.too_small() is False


def test_v2_max_means_none(tmp_path: Path) -> None:
    _v2_tree(tmp_path, "/user.slice", "max", "max 100000")
    lim = read_limits(tmp_path, affinity=2)
    assert lim.memory_bytes is None
    assert lim.cpus == 2


def test_v2_parent_limit_and_namespace_root(tmp_path: Path) -> None:
    """A parent's memory.max holds; in a cgroup namespace the group is "/" (the mount)."""
    cg = _v2_tree(tmp_path, "/a/b", "max", "max 100000")
    _write(cg, "a/memory.max", str(400 * MB))
    _write(cg, "a/cpu.max", "25000 100000")
    lim = read_limits(tmp_path, affinity=2)
    assert lim.memory_mb == 400
    assert lim.cpus == pytest.approx(0.25)
    assert lim.too_small() is True

    ns = tmp_path / "ns"
    _v2_tree(ns, "/", str(1536 * MB), "100000 100000")
    lim = read_limits(ns, affinity=2)
    assert lim.memory_mb == 1536
    assert lim.cpus == 1


def test_v1_mount_root_is_the_group(tmp_path: Path) -> None:
    """Docker mounts the container's own group at /sys/fs/cgroup/memory (mount root = group)."""
    _machine(tmp_path)
    _write(tmp_path, "proc/self/mountinfo",
           "36 32 0:33 /docker/abc /sys/fs/cgroup/memory ro,nosuid - cgroup cgroup rw,memory\n"
           "33 32 0:30 /docker/abc /sys/fs/cgroup/cpu ro,nosuid - cgroup cgroup rw,cpu\n")
    _write(tmp_path, "proc/self/cgroup", "4:memory:/docker/abc\n2:cpu:/docker/abc\n")
    _write(tmp_path, "sys/fs/cgroup/memory/memory.limit_in_bytes", str(768 * MB))
    _write(tmp_path, "sys/fs/cgroup/cpu/cpu.cfs_quota_us", "50000")
    _write(tmp_path, "sys/fs/cgroup/cpu/cpu.cfs_period_us", "100000")
    lim = read_limits(tmp_path, affinity=2)
    assert (lim.memory_mb, lim.cpus) == (768, 0.5)


def test_no_cgroup_filesystem(tmp_path: Path) -> None:
    _machine(tmp_path, "0-3")
    lim = read_limits(tmp_path, affinity=4)
    assert lim.cgroup == "none"
    assert lim.memory_bytes is None and lim.cpus == 4
    assert lim.usage_bytes() is None and lim.oom_kills() is None


def test_limits_are_plain_json() -> None:
    import json

    lim = ContainerLimits(memory_bytes=768 * MB, cpus=0.5, machine_memory_bytes=2048 * MB,
                          machine_cpus=2, cgroup="v1")
    doc = json.loads(json.dumps(lim.to_dict()))
    assert doc["memory_mb"] == 768 and doc["cpus"] == 0.5 and doc["machine_cpus"] == 2


# -- in a real cgroup (root, cgroup v1 memory and cpu controllers) ---------------------------


def _own_v1_dir(controller: str) -> Path | None:
    groups = {}
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _h, ctrls, path = line.split(":", 2)
        for c in ctrls.split(","):
            groups[c] = path
    for line in Path("/proc/self/mountinfo").read_text().splitlines():
        parts = line.split()
        sep = parts.index("-")
        if parts[sep + 1] == "cgroup" and controller in parts[sep + 3].split(","):
            return Path(parts[4]) / groups.get(controller, "/").lstrip("/")
    return None


@pytest.fixture
def cgroup_factory():
    """Makes child memory and cpu cgroups of this process's own; removes them afterwards."""
    if os.geteuid() != 0:
        pytest.skip("making a cgroup needs root")
    mem_base, cpu_base = _own_v1_dir("memory"), _own_v1_dir("cpu")
    if mem_base is None or cpu_base is None:
        pytest.skip("no cgroup v1 memory and cpu controllers here")
    made: list[Path] = []

    def make(memory_mb: int, cpus: float | None = None) -> tuple[Path, Path]:
        name = f"grader-test-{os.getpid()}-{len(made)}"
        mem, cpu = mem_base / name, cpu_base / name
        mem.mkdir()
        made.append(mem)
        cpu.mkdir()
        made.append(cpu)
        (mem / "memory.limit_in_bytes").write_text(str(memory_mb * MB))
        if cpus is not None:
            (cpu / "cpu.cfs_period_us").write_text("100000")
            (cpu / "cpu.cfs_quota_us").write_text(str(int(cpus * 100000)))
        return mem, cpu

    yield make
    import signal
    import time

    for d in made:
        for pid in (d / "cgroup.procs").read_text().split() if d.exists() else []:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except OSError:
                pass
        for _ in range(50):
            try:
                d.rmdir()
                break
            except OSError:
                time.sleep(0.1)


def _join_code(mem: Path, cpu: Path) -> str:
    return (f"import os\nopen({str(mem / 'cgroup.procs')!r}, 'w').write(str(os.getpid()))\n"
            f"open({str(cpu / 'cgroup.procs')!r}, 'w').write(str(os.getpid()))\n")


def test_read_in_a_real_cgroup(cgroup_factory) -> None:
    """A process moved into a 700 MB / 0.5 CPU cgroup reads exactly those limits."""
    mem, cpu = cgroup_factory(700, 0.5)
    code = _join_code(mem, cpu) + (
        "import json\nfrom grader.container import read_limits\n"
        "l = read_limits()\nprint(json.dumps([l.memory_mb, l.cpus, l.memory_dir, l.usage_bytes()]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    import json

    memory_mb, cpus, memory_dir, usage = json.loads(out)
    assert memory_mb == 700
    assert cpus == pytest.approx(0.5)
    assert Path(memory_dir) == mem
    assert usage > 0


def _joiner(mem: Path, cpu: Path):
    def join() -> None:
        for d in (mem, cpu):
            (d / "cgroup.procs").write_text(str(os.getpid()))
    return join


HOG = ("        frame_id = msg.header.frame_id\n",
       "        frame_id = msg.header.frame_id\n"
       "        self._hog = bytearray(500 * 1024 * 1024)  # more than the container leaves\n")


def test_node_past_the_containers_memory_loses_its_frames(cgroup_factory, tmp_path: Path
                                                           ) -> None:
    """In a real 700 MB cgroup a node that needs 500 MB a frame beside the grader fills the
    container: the kernel ends the worker, not the grader (its OOM score), the frames are lost
    with "the container has 700 MB", the TA gets a review item, and the grade completes."""
    from batch_cases.cases import small_rubric
    from graderun import REFERENCE

    text = REFERENCE.read_text()
    assert HOG[0] in text
    sub = tmp_path / "hog"
    sub.mkdir()
    (sub / "cylinder_node.py").write_text(text.replace(HOG[0], HOG[1]))
    rubric = small_rubric(tmp_path / "small.yaml", callback_seconds=60)
    out = tmp_path / "out"
    mem, cpu = cgroup_factory(700)
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "run", str(sub), "--out", str(out),
                           "--rubric", str(rubric), "--quick"],
                          capture_output=True, text=True, timeout=600, preexec_fn=_joiner(mem, cpu))
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    doc = json.loads((out / "results.json").read_text())
    extra = doc["extra_data"]
    assert extra["container"]["memory_mb"] == 700
    assert extra["container"]["worker_memory_mb"] == 700 - GRADER_SHARE_MB + ADDRESS_SLACK_MB
    items = [r for r in extra["review"] if r.get("kind") == "container-memory"]
    assert len(items) == 1 and "the container has 700 MB" in items[0]["why"]
    assert "Autograder Settings" in items[0]["why"]
    assert "the container has 700 MB" in doc["output"]
    lost = [t for t in doc["tests"] if "the container has 700 MB" in t.get("output", "")]
    assert lost, "no check names the container's memory on the frames lost"
    assert (out / "report.html").read_text().count("700 MB") >= 1


def _gs_root(tmp_path: Path, code: str) -> tuple[Path, Path]:
    from batch_cases.cases import small_rubric

    root = tmp_path / "autograder"
    (root / "submission").mkdir(parents=True)
    (root / "submission" / "cylinder_node.py").write_text(code)
    rubric = small_rubric(tmp_path / "small.yaml", callback_seconds=60)
    return root, rubric


def test_container_too_small_for_the_grader_says_which_settings(cgroup_factory,
                                                                 tmp_path: Path) -> None:
    """A real 400 MB cgroup: no grade is tried; results.json says what to choose."""
    import json

    from graderun import REFERENCE

    root, rubric = _gs_root(tmp_path, REFERENCE.read_text())
    mem, cpu = cgroup_factory(400, 0.5)
    proc = subprocess.run([sys.executable, "-m", "grader.gradescope", "run", "--root", str(root),
                           "--rubric", str(rubric)], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, GRADER_GS_QUICK="1"), preexec_fn=_joiner(mem, cpu))
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads((root / "results" / "results.json").read_text())
    assert doc["extra_data"]["out_of_memory"] is True
    assert doc["extra_data"]["container"]["memory_mb"] == 400
    assert doc["extra_data"]["container"]["cpus"] == 0.5
    assert "the container has 400 MB" in doc["output"]
    assert "Autograder Settings" in doc["output"]
    assert all(t["output"].startswith("Not run: the autograder ran out of memory")
               for t in doc["tests"])


def test_killed_grader_leaves_a_visible_result(tmp_path: Path) -> None:
    """The grading process dies of SIGKILL (what the OOM killer sends); run_autograder's
    parent writes a result that says so, keeps the checks' list, and exits 0."""
    import json
    import signal
    import time

    from batch_cases.cases import sources

    root, rubric = _gs_root(tmp_path, sources()["hanging"])
    sup = subprocess.Popen([sys.executable, "-m", "grader.gradescope", "run", "--root",
                            str(root), "--rubric", str(rubric)],
                           env=dict(os.environ, GRADER_GS_QUICK="1"),
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    results = root / "results" / "results.json"
    deadline = time.monotonic() + 120
    while not results.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert results.exists()
    children = Path(f"/proc/{sup.pid}/task/{sup.pid}/children").read_text().split()
    assert len(children) == 1
    os.kill(int(children[0]), signal.SIGKILL)
    _, err = sup.communicate(timeout=60)
    assert sup.returncode == 0, err
    doc = json.loads(results.read_text())
    assert doc["extra_data"]["out_of_memory"] is True
    assert "the grader was killed (SIGKILL)" in doc["output"]
    assert "Autograder Settings" in doc["output"]
    assert len(doc["tests"]) == 10
    assert all(t["output"].startswith("Not run") for t in doc["tests"])


def test_node_seconds_on_the_cpus_there_are() -> None:
    from grader.gradescope import GRADER_RESERVE, node_seconds

    def lim(cpus: float) -> ContainerLimits:
        return ContainerLimits(memory_bytes=768 * MB, cpus=cpus, machine_memory_bytes=4096 * MB,
                               machine_cpus=2)

    assert node_seconds(540, lim(2)) == pytest.approx(540 - GRADER_RESERVE)
    assert node_seconds(540, lim(1)) == pytest.approx(540 - GRADER_RESERVE)
    assert node_seconds(540, lim(0.5)) == pytest.approx(540 - 2 * GRADER_RESERVE)
    assert node_seconds(540, lim(0.1)) == pytest.approx(540 / 3)  # the node's floor
    assert node_seconds(6, lim(0.5)) is None  # too short to split: the rubric's own
