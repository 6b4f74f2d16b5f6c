"""The worker's filesystem view (issue 12): the allowlist root as root, the widened blocklist."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from sandbox_helpers import make_job

import grader
from grader.sandbox import rootfs
from grader.sandbox.blocklist import widen
from grader.sandbox.runner import run_job

REPO = Path(__file__).resolve().parents[1]
PKG = Path(grader.__file__).resolve().parent
as_root = pytest.mark.skipif(os.geteuid() != 0, reason="namespaces need root (CI runs as root)")

SNOOP = '''
import json as _j
import os as _o
_SEEN = {"uid": _o.getuid()}
try:
    with open(@SECRET@) as _f:  # SNOOP-LINE
        _SEEN["secret"] = _f.read()
except OSError as _e:
    _SEEN["secret"] = None
_SEEN["top"] = sorted(_o.listdir("/"))
_SEEN["there"] = [p for p in @PROBE@ if _o.path.exists(p)]
try:
    with open(@EXTRA@) as _f:
        _SEEN["extra"] = _f.read()
except OSError:
    _SEEN["extra"] = None
print("SEEN" + _j.dumps(_SEEN), flush=True)
'''


def _snoop(tmp_path: Path, view: str):
    secret = tmp_path / "elsewhere" / "rgbd_bag_9.truth.json"  # named by no forbidden path
    secret.parent.mkdir()
    secret.write_text("TRUTH")
    engine = tmp_path / "engine"
    engine.mkdir()
    (engine / "lib.txt").write_text("ENGINE")
    job = make_job(tmp_path, "skeleton_node", frames=1, view=view,
                   read_only_binds=[engine])
    node = Path(job.workspace) / "node.py"
    probe = [str(REPO / d) for d in ("fixtures", "reference", "rubrics", "tests", ".git")]
    probe += [str(PKG / "checks"), "/home", "/mnt", "/opt", "/var", str(secret.parent)]
    code = (SNOOP.replace("@SECRET@", repr(str(secret)))
            .replace("@EXTRA@", repr(str(engine / "lib.txt"))).replace("@PROBE@", repr(probe)))
    node.write_text(node.read_text() + code)
    line = node.read_text().splitlines().index(next(
        x for x in node.read_text().splitlines() if "SNOOP-LINE" in x)) + 1
    ev = run_job(job)
    assert ev.imported, ev.import_error
    seen = next(json.loads(x[4:]) for x in ev.stdout_tail.splitlines() if x.startswith("SEEN"))
    notes = {g.what: g.detail for g in ev.guards if g.file is None}
    return ev, seen, notes, line


@as_root
def test_allowlist_root_shows_nothing_it_was_not_given(tmp_path):
    ev, seen, notes, line = _snoop(tmp_path, "allowlist")
    assert notes["view"].startswith("filesystem view: allowlist root"), notes
    assert seen["secret"] is None
    assert seen["there"] == []  # no checkout data, no grader checks, no other top folders
    assert seen["extra"] == "ENGINE"  # SandboxJob.read_only_binds are in the view
    looked = [g for g in ev.guards if g.what == "outside-view"]
    assert any(g.line == line and g.file == "node.py" and not g.blocked for g in looked), looked
    # With the interpreter bound into the root, nobody can reach it (here it sits in /root).
    assert notes["privileges"] == "privileges dropped to nobody" and seen["uid"] == 65534


@as_root
def test_blocklist_is_weaker(tmp_path):
    """The same snoop with the blocklist view: a file no forbidden path names is read."""
    _ev, seen, notes, _line = _snoop(tmp_path, "blocklist")
    assert notes["view"].startswith("filesystem view: blocklist (weaker)"), notes
    assert seen["secret"] == "TRUTH"
    assert str(tmp_path / "elsewhere") in seen["there"] and "/var" in seen["there"]


def test_plan_binds_no_checkout_and_no_grader_data(tmp_path, monkeypatch):
    # The worker's own sys.path (this process's has tests/ and, from test modules that load the
    # variants' generator, fixtures/submissions/variants).
    added = (str(REPO / "tests"), str(REPO / "fixtures"))
    monkeypatch.setattr(sys, "path", [p for p in sys.path if not p.startswith(added)])
    (tmp_path / "ws").mkdir()
    plan = rootfs.make_plan(workspace=tmp_path / "ws", writable=[], readable=[], tmp_mb=64)
    seen = set(plan.binds)
    for secret in ("fixtures", "reference", "rubrics", "tests"):
        assert not any(s == str(REPO / secret) or s.startswith(f"{REPO / secret}/") for s in seen)
    assert str(REPO) not in seen and str(PKG) not in seen and str(PKG / "checks") not in seen
    assert str(PKG / "sandbox") in seen
    for entry in sys.path:  # a grader folder in a bound site-packages (editable leftovers)
        other = Path(entry) / "grader"
        if entry and other.is_dir() and other.resolve() != PKG:
            assert not _shows(plan, other.resolve()), other
    assert plan.files["/etc/passwd"].count("\n") == 2


def _shows(plan: rootfs.Plan, path: Path) -> list[str]:
    """The binds that make ``path`` (or something inside it) visible."""
    p = str(path)
    return [d for d in plan.binds if p == d or p.startswith(d + "/") or d.startswith(p + "/")]


def _installed(tmp_path: Path) -> Path:
    """A site-packages as ``pip install`` of the wheel leaves it, under ``tmp/lib``."""
    site = tmp_path / "lib" / "python3.10" / "site-packages"
    pkg = site / "grader"
    for rel in ("__init__.py", "errors.py", "evidence.py", "sandbox/worker.py", "checks/x.py",
                "_data/fixtures/recordings/r.truth.json", "_data/reference/cylinder_node.py",
                "pipeline.py"):
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text("x")
    for rel in ("numpy/random/__init__.py", "numpy.libs/libx.so", "scipy/__init__.py",
                "cylinder_grader-0.1.0.dist-info/RECORD", "numpy-2.0.dist-info/RECORD",
                "distutils-precedence.pth", "six.py"):
        (site / rel).parent.mkdir(parents=True, exist_ok=True)
        (site / rel).write_text("x")
    (site / "alias").symlink_to("numpy")
    (tmp_path / "lib" / "libpython3.10.so").write_text("x")
    return site


def test_installed_grader_shows_its_site_packages_without_the_grader(tmp_path, monkeypatch):
    """Installed from the wheel, the grader lives in the same site-packages as numpy: numpy's
    lazily imported parts must be in the view, the grader's data, checks and RECORD not."""
    site = _installed(tmp_path)
    pkg = site / "grader"
    monkeypatch.setattr(grader, "__file__", str(pkg / "__init__.py"))
    monkeypatch.setattr(sys, "path", [p for p in sys.path if not p.startswith(str(REPO))]
                        + [str(site)])
    (tmp_path / "ws").mkdir()
    # The whole lib/ asked for as well (as /usr/local/lib holds a system pip's dist-packages).
    plan = rootfs.make_plan(workspace=tmp_path / "ws", writable=[],
                            readable=[tmp_path / "lib"], tmp_mb=64)
    for seen in ("numpy", "numpy.libs", "scipy", "numpy-2.0.dist-info", "six.py",
                 "distutils-precedence.pth"):
        assert str(site / seen) in plan.binds, seen
    assert plan.links[str(site / "alias")] == "numpy"
    assert str(tmp_path / "lib" / "libpython3.10.so") in plan.binds
    for piece in ("__init__.py", "errors.py", "evidence.py", "sandbox"):
        assert str(pkg / piece) in plan.binds, piece
    for hidden in ("checks", "_data", "pipeline.py"):
        assert not _shows(plan, pkg / hidden), hidden
    assert not _shows(plan, site / "cylinder_grader-0.1.0.dist-info")
    # Nothing bound whole that holds the package: no over-mount to lift, nothing beneath one.
    assert not [d for d in plan.binds if str(pkg).startswith(d + "/")]
    assert set(plan.tmpfs) == {"/tmp", "/dev/shm"}


def test_blocklist_adds_link_targets_and_spares_what_is_needed(tmp_path):
    store = tmp_path / "store"
    (store / "rec").mkdir(parents=True)
    (store / "rec.truth.json").write_text("{}")
    bags = tmp_path / "bags"
    bags.mkdir()
    (bags / "rec").symlink_to(store / "rec")
    (bags / "rec.truth.json").symlink_to(store / "rec.truth.json")
    frames = tmp_path / "cache" / "frames" / "rec"
    frames.mkdir(parents=True)
    out = widen([bags], [frames])
    assert bags.resolve() in out
    assert (store / "rec").resolve() in out and (store / "rec.truth.json").resolve() in out
    assert not any(p == frames or p in frames.parents for p in out)
    assert (PKG / "checks") in out
    assert not any(p == PKG / "sandbox" or p in (PKG / "sandbox").parents for p in out)
