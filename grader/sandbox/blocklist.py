"""What the weaker blocklist view hides beyond the paths it is given (the view without root)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from urllib.parse import unquote, urlparse

from grader.sandbox.rootfs import GRADER_PIECES

MAX_SCANNED = 20000  # entries looked at for symbolic links under the given folders
MAX_DEPTH = 4
AUTOGRADER = Path("/autograder")  # Gradescope's; AUTOGRADER_ROOT names another (tests)


def widen(forbidden: list[Path], keep: list[Path]) -> list[Path]:
    """The forbidden paths, plus the real paths behind every symbolic link found in them, the
    autograder's folders, the grader's source or wheel folder and its cache, each cut down to
    the parts that hold nothing the worker needs.

    A blocklist only hides what it is told about: a course's truth behind links in ``--bags``,
    in the wheel the autograder was installed from, or in the cache, would be readable.

    Args:
        forbidden: The job's forbidden paths.
        keep: What the worker must still reach (workspace, frame inputs, import roots); the
            interpreter, its libraries and the grader's sandbox modules are added here.

    Returns:
        Real paths, without duplicates, in a stable order.
    """
    keep = [Path(os.path.realpath(p)) for p in [*keep, *_runtime()]]
    out: list[Path] = []
    for f in forbidden:
        out.append(Path(os.path.realpath(f)))
        out += _link_targets(Path(f))
    for root in _install_folders():
        out += _cover(root, keep)
    seen: set[Path] = set()
    return [p for p in out if not (p in seen or seen.add(p))]


def _runtime() -> list[Path]:
    import grader

    pkg = Path(grader.__file__).resolve().parent
    paths = [Path(sys.executable), Path(os.__file__).parent, pkg / "recordings"]
    # The worker's sys.path, not this process's: no working folder (-P), no checkout.
    skip = {pkg.parent, Path.cwd().resolve()}
    paths += [Path(p) for p in sys.path if p and os.path.exists(p) and Path(p).resolve() not in skip]
    return paths + [pkg / piece for piece in GRADER_PIECES]


def _link_targets(root: Path) -> list[Path]:
    """Real paths of the symbolic links at or under ``root`` (bounded)."""
    found: list[Path] = []
    if root.is_symlink():
        found.append(Path(os.path.realpath(root)))
    if not root.is_dir():
        return found
    budget = MAX_SCANNED
    stack = [(str(root), 0)]
    while stack and budget > 0:
        folder, depth = stack.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for e in entries[:budget]:
            budget -= 1
            if e.is_symlink():
                found.append(Path(os.path.realpath(e.path)))
            elif e.is_dir(follow_symlinks=False) and depth < MAX_DEPTH:
                stack.append((e.path, depth + 1))
    return found


def _install_folders() -> list[Path]:
    """The autograder's folder, the grader's source checkout or wheel folder, its bundled data,
    other ``grader`` folders on the path (an editable install leaves ``grader/_data`` in
    site-packages) and the cache."""
    import grader
    from grader.resources import cache_dir

    pkg = Path(grader.__file__).resolve().parent
    named = Path(os.environ.get("AUTOGRADER_ROOT") or AUTOGRADER)
    roots = [p for p in sorted({AUTOGRADER, named}) if p.is_dir()]
    if (pkg.parent / "pyproject.toml").exists():
        roots.append(pkg.parent)
    roots.append(pkg)
    for entry in sys.path:
        other = Path(entry or ".") / "grader"
        if other.is_dir() and other.resolve() != pkg:
            roots.append(other.resolve())
    src = _installed_from()
    if src is not None:
        roots.append(src)
    roots.append(cache_dir())
    return [Path(os.path.realpath(r)) for r in roots]


def _installed_from() -> Path | None:
    """The folder the grader was installed from (the wheel's folder, or the source tree)."""
    from importlib import metadata

    try:
        text = metadata.distribution("cylinder-grader").read_text("direct_url.json")
    except metadata.PackageNotFoundError:
        return None
    try:
        url = urlparse(json.loads(text or "{}").get("url", ""))
    except (ValueError, AttributeError):
        return None
    if url.scheme != "file":
        return None
    path = Path(unquote(url.path))
    return path.parent if path.is_file() else path if path.is_dir() else None


def _cover(root: Path, keep: list[Path], depth: int = 3) -> list[Path]:
    """The largest parts of ``root`` that hold nothing of ``keep``."""
    # Plain strings: pathlib's ``parents`` made this walk cost a second per job.
    kept = [str(k) for k in keep]
    return [Path(p) for p in _cover_str(str(root), set(kept), kept, depth)]


def _cover_str(root: str, keep: set[str], kept: list[str], depth: int) -> list[str]:
    if not os.path.exists(root) or root in keep:
        return []
    prefix = root if root.endswith(os.sep) else root + os.sep
    if not any(k.startswith(prefix) for k in kept):
        return [root]
    if depth == 0:
        return []
    try:
        children = sorted(os.path.join(root, n) for n in os.listdir(root))
    except OSError:
        return []
    out: list[str] = []
    for c in children:
        if not os.path.islink(c):  # a link's target is not a part of root
            out += _cover_str(c, keep, kept, depth - 1)
    return out
