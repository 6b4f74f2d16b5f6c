"""run_autograder in a cgroup with Gradescope's memory and CPU limits: outcome, memory, time.

Usage (as root, on a machine with cgroup v1 ``memory`` and ``cpu`` controllers or cgroup v2)::

    .venv/bin/python bench/container.py --memory 768M --cpus 0.5 \\
        [--subjects reference stage_bytes slow_dense_normals] [--layout dev|installed]
        [--root DIR] [--full-from DIR] [--json out.json]

Lays out a Gradescope root once (``--root`` reuses one): ``installed`` runs the zip's own
setup.sh (``--python``, default python3.10, makes ROOT/venv; the wheel is installed with its
dependencies; the 1280x720 recordings are prepared); ``dev``
runs the checkout's own interpreter (this venv) with the zip's run_autograder and rubric and a
prepared ROOT/cache. Then, per subject, it makes a child memory cgroup (under this process's
own, so every limit above still holds) and a child cpu cgroup, puts run_autograder in both,
and prints: the outcome (ok, partial, Killed, a visible "too small" result), the score, wall
seconds, the cgroup's peak memory (memory.max_usage_in_bytes / memory.peak: page cache
included) and its peak anonymous memory (sampled ``total_rss`` / ``anon``), the peak of the
grader's process and of the worker (VmHWM and the largest RssAnon seen, sampling
/proc/PID/status of every process in the group every 0.1 s), the OOM kills, and the CPU
throttling (cpu.stat nr_throttled, throttled_time). The cgroups are removed afterwards.

Subjects: ``reference``; ``stage_bytes`` (the reference publishing five full-size stage clouds
-- the whole input cloud, the box, the voxel grid, the planes removed and the candidates --
each with ``msg.data = <bytes>``, so Humble's setter checks every byte); any variant of
fixtures/submissions/variants (``slow_dense_normals``: ~10 s a frame).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from grader.container import read_limits  # noqa: E402

MB = 1024 * 1024
PERIOD_US = 100_000
SAMPLE = 0.1

# The reference's one stage publisher block and its conversion, rewritten for stage_bytes.
_BUF = ("        buf = array.array('B')\n        buf.frombytes(data.tobytes())\n"
        "        msg.data = buf\n")
_PUBS = "        self.pub_stage3 = self.create_publisher(PointCloud2, 'pipeline/stage3_candidates', 10)\n"
_PUBLISH = "        self.pub_stage3.publish(self.numpy_to_pc2_rgb(*stages['candidates'], frame_id))\n"


def stage_bytes_source() -> str:
    """The reference, publishing five full-size stage clouds as ``bytes``."""
    text = (REPO / "reference" / "cylinder_node.py").read_text("utf-8")
    for old in (_BUF, _PUBS, _PUBLISH):
        if old not in text:
            raise SystemExit(f"stage_bytes: the reference no longer has {old.strip()!r}")
    text = text.replace(_BUF, "        msg.data = data.tobytes()\n")
    text = text.replace(_PUBS, _PUBS + (
        "        self.pub_input = self.create_publisher(PointCloud2, 'pipeline/stage_input', 10)\n"
        "        self.pub_stage2 = self.create_publisher(PointCloud2, 'pipeline/stage2_voxel', 10)\n"))
    text = text.replace(_PUBLISH, _PUBLISH + (
        "        self.pub_stage2.publish(self.numpy_to_pc2_rgb(*stages['voxel'], frame_id))\n"
        "        cols = np.empty((len(pts), 3), dtype=np.float32)\n"
        "        rgb_all = packed.view(np.uint32)\n"
        "        cols[:, 0] = (rgb_all >> 16) & 0xFF\n"
        "        cols[:, 1] = (rgb_all >> 8) & 0xFF\n"
        "        cols[:, 2] = rgb_all & 0xFF\n"
        "        cols *= 1.0 / 255.0\n"
        "        self.pub_input.publish(self.numpy_to_pc2_rgb(pts, cols, frame_id))\n"))
    return text


def subject(name: str, dest: Path) -> Path:
    """The submission folder for a subject name."""
    from gradescope_run import submission

    if name == "stage_bytes":
        out = dest / name
        out.mkdir(parents=True, exist_ok=True)
        (out / "cylinder_node.py").write_text(stage_bytes_source(), "utf-8")
        return out
    return submission(name, dest)


# -- the root -----------------------------------------------------------------------------


def dev_root(rubric_path: Path, root: Path, full_from: Path | None) -> None:
    """Lay out ``root`` as /autograder with this checkout's interpreter as the grader's."""
    from grader.gradescope import RUN_AUTOGRADER, rubric_files
    from grader.rubric import load_rubric

    rubric = load_rubric(rubric_path)
    src = root / "source"
    for rel, data in rubric_files(rubric).items():
        p = src / "rubric" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    ra = src / "run_autograder"
    ra.write_text(RUN_AUTOGRADER.format(rubric=rubric_path.name), "utf-8")
    ra.chmod(0o755)
    if full_from is not None:
        shutil.copytree(full_from, root / "cache" / "full", dirs_exist_ok=True)
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "grader.gradescope", "prepare", "--root", str(root),
                    "--rubric", str(src / "rubric" / rubric_path.name)], cwd=root, check=True,
                   env=dict(os.environ, GRADER_CACHE=str(root / "cache")))
    print(f"setup (prepare): {time.monotonic() - t0:.1f} s", flush=True)


def installed_root(rubric_path: Path, root: Path, full_from: Path | None, python: str) -> None:
    """Lay out ``root`` as setup.sh does: the zip unpacked, the wheel installed into
    ROOT/venv from ``python`` with its dependencies, the 1280x720 recordings prepared."""
    sys.path.insert(0, str(REPO / "tests"))
    from graderun import install_autograder

    zpath = root / "autograder.zip"
    subprocess.run([sys.executable, "-m", "grader.cli", "gradescope", "build", "--out",
                    str(zpath), "--rubric", str(rubric_path)], check=True, cwd=REPO)
    if full_from is not None:
        shutil.copytree(full_from, root / "cache" / "full", dirs_exist_ok=True)
    t0 = time.monotonic()
    install_autograder(zpath, root, python, quick=False)
    print(f"setup.sh: {time.monotonic() - t0:.1f} s", flush=True)


def python_of(root: Path) -> str:
    """The interpreter run_autograder uses in this root."""
    venv = root / "venv" / "bin" / "python"
    return str(venv) if venv.exists() else sys.executable


# -- cgroups ------------------------------------------------------------------------------


class Cgroup:
    """A child memory cgroup and a child cpu cgroup of this process's own (v1 or v2)."""

    def __init__(self, name: str, memory: int | None, cpus: float | None) -> None:
        lim = read_limits()
        self.version = lim.memory_version
        if lim.memory_dir is None:
            raise SystemExit("no memory cgroup found for this process")
        base = Path(lim.memory_dir)
        self.mem = base / name
        self.mem.mkdir()
        self.cpu = None
        if self.version == "v1":
            self.cpu = _v1_dir("cpu") / name
            self.cpu.mkdir()
            if memory is not None:
                (self.mem / "memory.limit_in_bytes").write_text(str(memory))
                # No swap on these machines; where there is, the limit covers it too.
                sw = self.mem / "memory.memsw.limit_in_bytes"
                if sw.exists():
                    try:
                        sw.write_text(str(memory))
                    except OSError:
                        pass
            if cpus is not None:
                (self.cpu / "cpu.cfs_period_us").write_text(str(PERIOD_US))
                (self.cpu / "cpu.cfs_quota_us").write_text(str(int(cpus * PERIOD_US)))
        else:
            (base / "cgroup.subtree_control").write_text("+memory +cpu")
            if memory is not None:
                (self.mem / "memory.max").write_text(str(memory))
                (self.mem / "memory.swap.max").write_text("0")
            if cpus is not None:
                (self.mem / "cpu.max").write_text(f"{int(cpus * PERIOD_US)} {PERIOD_US}")

    def join(self) -> None:
        """Move the calling process into the groups (a preexec_fn)."""
        pid = str(os.getpid())
        (self.mem / "cgroup.procs").write_text(pid)
        if self.cpu is not None:
            (self.cpu / "cgroup.procs").write_text(pid)

    def pids(self) -> list[int]:
        try:
            return [int(x) for x in (self.mem / "cgroup.procs").read_text().split()]
        except (OSError, ValueError):
            return []

    def anon_bytes(self) -> int:
        key = "total_rss" if self.version == "v1" else "anon"
        return _stat(self.mem / "memory.stat").get(key, 0)

    def peak_bytes(self) -> int:
        name = "memory.max_usage_in_bytes" if self.version == "v1" else "memory.peak"
        try:
            return int((self.mem / name).read_text())
        except (OSError, ValueError):
            return 0

    def oom_kills(self) -> int:
        name = "memory.oom_control" if self.version == "v1" else "memory.events"
        return _stat(self.mem / name).get("oom_kill", 0)

    def throttling(self) -> dict[str, float]:
        d = self.cpu if self.cpu is not None else self.mem
        st = _stat(d / "cpu.stat")
        if self.version == "v1":
            return {"nr_periods": st.get("nr_periods", 0), "nr_throttled": st.get("nr_throttled", 0),
                    "throttled_s": st.get("throttled_time", 0) / 1e9}
        return {"nr_periods": st.get("nr_periods", 0), "nr_throttled": st.get("nr_throttled", 0),
                "throttled_s": st.get("throttled_usec", 0) / 1e6}

    def kill(self) -> None:
        """SIGKILL every process left in the group (an interrupted bench)."""
        import signal

        for pid in self.pids():
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass

    def remove(self) -> None:
        for d in (self.mem, self.cpu):
            if d is None or not d.exists():
                continue
            for _ in range(50):
                try:
                    d.rmdir()
                    break
                except OSError:
                    time.sleep(0.1)


def _v1_dir(controller: str) -> Path:
    """This process's group folder in a v1 controller's hierarchy."""
    groups = {}
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _h, ctrls, path = line.split(":", 2)
        for c in ctrls.split(","):
            groups[c] = path
    for line in Path("/proc/self/mountinfo").read_text().splitlines():
        parts = line.split()
        sep = parts.index("-")
        if parts[sep + 1] == "cgroup" and controller in parts[sep + 3].split(","):
            return Path(parts[4]) / groups[controller].lstrip("/")
    raise SystemExit(f"no cgroup v1 {controller} controller mounted")


def _stat(path: Path) -> dict[str, int]:
    out = {}
    try:
        for line in path.read_text().splitlines():
            k, _, v = line.partition(" ")
            try:
                out[k] = int(v)
            except ValueError:
                pass
    except OSError:
        pass
    return out


def _status(pid: int) -> dict[str, int]:
    """VmHWM, RssAnon and VmPeak of a process, in bytes."""
    out = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            k, _, v = line.partition(":")
            if k in ("VmHWM", "RssAnon", "VmPeak"):
                out[k] = int(v.split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return out


def _role(pid: int) -> str | None:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    text = " ".join(c.decode(errors="replace") for c in cmd)
    if "grader.sandbox.worker" in text:
        return "worker"
    if "grader.gradescope" in text:
        return "grader"
    return None


class Sampler:
    """Samples every process of the group: per role, the largest VmHWM and RssAnon seen.

    The grader's role is the process that grades; when run_autograder supervises it (a
    parent that only waits), both are "grader" processes and the largest is reported.
    """

    def __init__(self, cg: Cgroup) -> None:
        self.cg = cg
        self.peak: dict[str, dict[str, int]] = {}
        self.anon_peak = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.anon_peak = max(self.anon_peak, self.cg.anon_bytes())
            for pid in self.cg.pids():
                role = _role(pid)
                if role is None:
                    continue
                st = _status(pid)
                cur = self.peak.setdefault(role, {"VmHWM": 0, "RssAnon": 0, "VmPeak": 0})
                for k, v in st.items():
                    cur[k] = max(cur[k], v)
            self._stop.wait(SAMPLE)

    def __enter__(self) -> Sampler:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.thread.join()


# -- one run ------------------------------------------------------------------------------


def run_one(root: Path, sub: Path, memory: int | None, cpus: float | None, n: int) -> dict:
    """run_autograder on ``sub`` in fresh cgroups; outcome, score, wall, memory, throttling."""
    shutil.rmtree(root / "submission", ignore_errors=True)
    shutil.rmtree(root / "results", ignore_errors=True)
    shutil.copytree(sub, root / "submission") if sub.is_dir() else (
        (root / "submission").mkdir(), shutil.copy2(sub, root / "submission" / sub.name))
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), GRADER_PYTHON=python_of(root),
               GRADER_CACHE=str(root / "cache"))
    for k in ("GRADER_GS_TIMEOUT", "GRADER_GS_QUICK"):
        env.pop(k, None)
    cg = Cgroup(f"bench-container-{os.getpid()}-{n}", memory, cpus)
    try:
        with Sampler(cg) as sampler:
            t0 = time.monotonic()
            try:
                proc = subprocess.run(["bash", str(root / "source" / "run_autograder")],
                                      env=env, capture_output=True, text=True,
                                      preexec_fn=cg.join)
            except BaseException:
                cg.kill()
                raise
            wall = time.monotonic() - t0
        out = {"rc": proc.returncode, "wall": wall, "cgroup_peak": cg.peak_bytes(),
               "anon_peak": sampler.anon_peak, "oom_kills": cg.oom_kills(),
               "throttling": cg.throttling(), "procs": sampler.peak,
               "stderr_tail": proc.stderr[-1500:]}
    finally:
        cg.remove()
    res = root / "results" / "results.json"
    doc = json.loads(res.read_text()) if res.exists() else None
    out["doc"] = doc
    full = root / "results" / "grader" / "results.json"
    extra = (json.loads(full.read_text()).get("extra_data") or {}) if full.exists() else {}
    out["seconds"] = {k: v for k, v in (extra.get("seconds") or {}).items()
                      if not k.startswith("check:")}
    samp = extra.get("sampling") or {}
    out["sampling"] = {k: samp[k] for k in ("sampled", "stride", "cut_by_budget") if k in samp}
    out["outcome"] = outcome(proc.returncode, doc)
    return out


def outcome(rc: int, doc: dict | None) -> str:
    """ok, partial (time), too-small (a visible memory result), Killed, or a fault."""
    if rc in (137, -9) and (doc is None or (doc.get("extra_data") or {}).get("partial")):
        return "Killed"
    if doc is None:
        return f"no results.json (exit {rc})"
    extra = doc.get("extra_data") or {}
    if extra.get("out_of_memory"):
        return "out of memory (visible result)"
    if extra.get("grader_fault"):
        return "grader fault"
    if extra.get("timed_out"):
        return "timed out (partial)"
    if extra.get("partial"):
        return f"partial (exit {rc})"
    return "ok"


def _mb(v: int | None) -> str:
    return "—" if not v else f"{v / MB:.0f}"


def parse_size(text: str) -> int:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([KMG]?)B?", text.strip().upper())
    if not m:
        raise argparse.ArgumentTypeError(f"bad size {text!r} (e.g. 768M, 2G)")
    scale = {"": 1, "K": 1024, "M": MB, "G": 1024 * MB}[m.group(2)]
    return int(float(m.group(1)) * scale)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--memory", type=parse_size, default=None, help="e.g. 768M (default: none)")
    p.add_argument("--cpus", type=float, default=None, help="e.g. 0.5 (default: no quota)")
    p.add_argument("--subjects", nargs="+", default=["reference", "stage_bytes",
                                                     "slow_dense_normals"])
    p.add_argument("--layout", choices=["dev", "installed"], default="dev")
    p.add_argument("--python", default=shutil.which("python3.10") or sys.executable,
                   help="the interpreter setup.sh makes the venv from (installed layout)")
    p.add_argument("--rubric", default=str(REPO / "rubrics" / "assignment1.yaml"))
    p.add_argument("--root", default=None, help="a prepared root to reuse (or to make here)")
    p.add_argument("--full-from", default=None,
                   help="seed ROOT/cache/full with rendered 1280x720 recordings")
    p.add_argument("--json", default=None, help="append each subject's row here (JSON lines)")
    args = p.parse_args(argv)
    if os.geteuid() != 0:
        print("bench/container.py makes cgroups: run it as root", file=sys.stderr)
        return 2
    import signal

    # A SIGTERM ends the bench through its finally blocks: its cgroups are removed.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    root = Path(args.root or tempfile.mkdtemp(prefix="autograder-", dir="/tmp"))
    if not (root / "cache").exists():
        root.mkdir(parents=True, exist_ok=True)
        os.chmod(root, 0o755)
        full = Path(args.full_from) if args.full_from else None
        if args.layout == "installed":
            installed_root(Path(args.rubric), root, full, args.python)
        else:
            dev_root(Path(args.rubric), root, full)
    print(f"root: {root} ({'installed' if (root / 'venv').exists() else 'dev'} layout); "
          f"limits: memory {_mb(args.memory)} MB, cpus {args.cpus or 'no quota'}", flush=True)
    subs = Path(tempfile.mkdtemp(prefix="container-subjects-"))
    header = (f"{'subject':<20} {'outcome':<30} {'score':>6} {'wall s':>7} {'cg peak':>8} "
              f"{'anon pk':>8} {'grader':>13} {'worker':>13} {'oom':>4} {'throttled':>14}")
    rows = []
    try:
        for n, name in enumerate(args.subjects):
            r = run_one(root, subject(name, subs), args.memory, args.cpus, n)
            doc = r["doc"] or {}
            g = r["procs"].get("grader", {})
            w = r["procs"].get("worker", {})
            th = r["throttling"]
            row = {"subject": name, "memory_mb": args.memory and args.memory // MB,
                   "cpus": args.cpus, "outcome": r["outcome"], "score": doc.get("score"),
                   "wall": round(r["wall"], 1), "cgroup_peak_mb": r["cgroup_peak"] // MB,
                   "anon_peak_mb": r["anon_peak"] // MB,
                   "grader_hwm_mb": g.get("VmHWM", 0) // MB,
                   "grader_anon_mb": g.get("RssAnon", 0) // MB,
                   "worker_hwm_mb": w.get("VmHWM", 0) // MB,
                   "worker_anon_mb": w.get("RssAnon", 0) // MB,
                   "worker_vmpeak_mb": w.get("VmPeak", 0) // MB,
                   "oom_kills": r["oom_kills"], "throttling": th,
                   "container": (doc.get("extra_data") or {}).get("container"),
                   "seconds": r["seconds"], "sampling": r["sampling"],
                   "load": [round(x, 2) for x in os.getloadavg()],
                   "output": str(doc.get("output", ""))[:600]}
            rows.append(row)
            if n == 0:
                print(header)
            score = "—" if doc.get("score") is None else f"{doc['score']:.2f}"
            print(f"{name:<20} {r['outcome']:<30} {score:>6} {r['wall']:>7.1f} "
                  f"{_mb(r['cgroup_peak']):>8} {_mb(r['anon_peak']):>8} "
                  f"{_mb(g.get('VmHWM')) + '/' + _mb(g.get('RssAnon')):>13} "
                  f"{_mb(w.get('VmHWM')) + '/' + _mb(w.get('RssAnon')):>13} "
                  f"{r['oom_kills']:>4} "
                  f"{int(th['nr_throttled']):>6} {th['throttled_s']:>6.1f} s", flush=True)
            if r["outcome"] != "ok":
                print(f"    output: {row['output'][:400]!r}", flush=True)
            if r["seconds"]:
                print(f"    seconds: {json.dumps(r['seconds'])}; sampling: "
                      f"{json.dumps(r['sampling'])}", flush=True)
            print(f"    load after: {row['load']}", flush=True)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
    finally:
        shutil.rmtree(subs, ignore_errors=True)
    print("(memory in MB; grader and worker: VmHWM/largest RssAnon of the process; "
          "cg peak includes page cache; anon pk: the group's anonymous memory, sampled)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
