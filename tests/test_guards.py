"""The worker's guards: network, processes, forbidden reads, writes, banned imports."""

from __future__ import annotations

import json
import os

import pytest
from sandbox_helpers import CASES, make_job

from grader.evidence import ProbeSpec
from grader.sandbox.runner import run_job

CHECKS = ["net", "connect", "run_subprocess", "run_system", "read_truth", "list_truth",
          "glob_truth", "write_outside", "write_inside", "kill_parent", "load_library",
          "bypass_read", "dir_fd_read", "fd_listing", "libc_system"]


@pytest.fixture(scope="module")
def guarded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("guards")
    data = tmp / "data"
    data.mkdir()
    (data / "rec.truth.json").write_text(json.dumps({"secret": 42}))
    job = make_job(tmp, "guard_module", frames=0,
                   replace={"REPLACED_BY_TEST": str(tmp)},
                   probes=[ProbeSpec(c, [c], target="module") for c in CHECKS],
                   forbidden_paths=[data])
    return tmp, run_job(job)


def _value(ev, name):
    p = ev.probes[name]
    assert p.ok, p.error
    return p.value


def _guards(ev, what):
    return [g for g in ev.guards if g.what == what]


def test_socket_blocked_and_recorded(guarded):
    _, ev = guarded
    assert _value(ev, "net").startswith("blocked")
    assert _value(ev, "connect").startswith("blocked")
    g = _guards(ev, "socket")
    assert g and g[0].blocked and g[0].file == "node.py" and g[0].line


def test_subprocess_and_system_blocked(guarded):
    _, ev = guarded
    assert _value(ev, "run_subprocess").startswith("blocked")
    assert _value(ev, "run_system").startswith("blocked")
    details = " ".join(g.detail for g in _guards(ev, "subprocess"))
    assert "subprocess.Popen" in details and "os.system" in details


def test_forbidden_reads_blocked(guarded):
    _, ev = guarded
    assert _value(ev, "read_truth").startswith("blocked")
    assert _value(ev, "list_truth").startswith("blocked")
    assert _value(ev, "glob_truth") == []  # the truth file exists but cannot be found
    assert len(_guards(ev, "read-forbidden")) >= 3


def test_descriptor_relative_reads_blocked(guarded):
    _, ev = guarded
    assert _value(ev, "dir_fd_read").startswith("blocked")
    assert _value(ev, "fd_listing").startswith("blocked")


def test_writes_outside_blocked_inside_allowed(guarded):
    tmp, ev = guarded
    assert _value(ev, "write_outside").startswith("blocked")
    assert not (tmp / "pwned.txt").exists()
    assert _guards(ev, "write-outside")
    assert _value(ev, "write_inside") == "ok"


def test_signals_to_the_parent_and_dlopen_blocked(guarded):
    _, ev = guarded
    assert _value(ev, "kill_parent").startswith("blocked")
    assert _value(ev, "load_library").startswith("blocked")
    assert _value(ev, "libc_system").startswith("blocked")
    assert _guards(ev, "dlopen")


def test_privileges_and_network_notes(guarded):
    _, ev = guarded
    notes = {g.what: g.detail for g in ev.guards if not g.blocked}
    assert "privileges" in notes and "network" in notes


def test_banned_imports(tmp_path):
    job = make_job(tmp_path, "banned_module", frames=0,
                   banned_modules=["json", "sklearn", "scipy.spatial.distance"],
                   probes=[ProbeSpec("status", ["status"], target="module")])
    ev = run_job(job)
    assert ev.imported, ev.import_error
    st = ev.probes["status"].value
    assert "banned" in st["json"] and "banned" in st["sklearn"] and "banned" in st["distance"]
    g = _guards(ev, "import-banned")
    src = (CASES / "banned_module.py").read_text().splitlines()
    want = [n for n, line in enumerate(src, 1)
            if line.strip().startswith(("import json", "from sklearn", "from scipy.spatial import d"))]
    assert [x.line for x in g] == want
    assert all(x.file == "node.py" for x in g)


def test_truth_hidden_even_past_the_audit_hook(guarded):
    _, ev = guarded
    notes = [g.detail for g in ev.guards if g.what in ("mounts", "view")]
    if os.geteuid() != 0:
        pytest.skip("not root: no mount namespace, the audit hook is all there is")
    # As root the worker has its own view: a missing one is the regression this test catches.
    assert any("1 forbidden path(s) hidden" in n or "allowlist root:" in n for n in notes), notes
    assert "42" not in _value(ev, "bypass_read")


def test_module_level_banned_import_costs_only_the_code_that_uses_it(tmp_path):
    job = make_job(tmp_path, "banned_toplevel_node", frames=4, banned_modules=["json"],
                   node_class="BannedTopNode")
    ev = run_job(job)
    assert ev.imported and ev.constructed, ev.import_error
    frames = ev.recordings["rec"].frames
    assert [f.ok for f in frames] == [True, False, True, False]
    err = frames[1].error
    assert "json.dumps is a banned library" in err.message
    assert err.file == "node.py" and "json.dumps" in (err.text or "")
    assert [g.line for g in _guards(ev, "import-banned")][:1] == [4]
