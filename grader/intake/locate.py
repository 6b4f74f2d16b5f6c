"""Find the student's node: which file to grade, its import name, and where its pipeline is."""

from __future__ import annotations

import ast
import configparser
import io
import re
import tokenize
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from grader.intake.workspace import Workspace

PIPELINE_METHODS = (
    "box_filter", "downsample", "estimate_normals", "find_plane_ransac",
    "find_single_cylinder", "rgb_to_hsv",
)
_ENTRY = re.compile(r"^\s*[\w.-]+\s*=\s*([\w.]+)\s*:\s*[\w.]+", re.M)


@dataclass
class Located:
    """What ``locate`` decided about a workspace.

    Attributes:
        graded_file: Relative posix path of the file whose node is graded, or None.
        module_name: Dotted import name of that file as it imports after ``colcon build``.
        import_roots: Absolute folders to put on ``sys.path``, most specific first.
        node_class: Name of the Node subclass to construct, or None.
        pipeline_class: Name of the pipeline class, or None (module-level functions instead).
        pipeline_file: Relative path of the file defining the pipeline, or None.
        pipeline_functions: Module-level pipeline functions of ``pipeline_file`` (if no class).
        pipeline_module: Dotted import name of ``pipeline_file``, or None.
        helper_modules: ``(module, file, functions)`` of each module of the submission the
            node imports that defines skeleton helpers (``rgb_to_hsv``, ...) at module level:
            the probes look for the helpers there too (``pipeline.py`` beside the node).
        candidates: One dict per relevant file: ``file``, ``module``, ``kind``, ``classes``,
            ``functions``, ``chosen``, ``why``, ``problems``.
        reason: One sentence saying why ``graded_file`` was chosen.
        nothing_gradable: A specific explanation when there is no node to grade, else None.
    """

    graded_file: str | None = None
    module_name: str | None = None
    import_roots: list[Path] = field(default_factory=list)
    node_class: str | None = None
    pipeline_class: str | None = None
    pipeline_file: str | None = None
    pipeline_functions: list[str] = field(default_factory=list)
    pipeline_module: str | None = None
    helper_modules: list[tuple[str, str, list[str]]] = field(default_factory=list)
    candidates: list[dict] = field(default_factory=list)
    reason: str = ""
    nothing_gradable: str | None = None


@dataclass
class _Module:
    """What one parsed .py file contains that matters for locating the node."""

    path: str
    module: str
    tree: ast.Module | None = None
    problems: list[str] = field(default_factory=list)
    looks_like_node: bool = False  # text mentions Node and PointCloud2 (for unparseable files)
    nodes: list[str] = field(default_factory=list)  # Node subclasses subscribing to PointCloud2
    weak_nodes: list[str] = field(default_factory=list)  # Node subclasses, other subscriptions
    bare_nodes: list[str] = field(default_factory=list)  # Node subclasses, no subscription
    pipelines: list[str] = field(default_factory=list)
    functions: list[str] = field(default_factory=list)
    imported: set[str] = field(default_factory=set)  # names imported from other modules
    imported_modules: set[str] = field(default_factory=set)
    classes: list[ast.ClassDef] = field(default_factory=list)
    node_aliases: set[str] = field(default_factory=lambda: {"Node"})
    pc2_aliases: set[str] = field(default_factory=lambda: {"PointCloud2"})


def locate(ws: Workspace) -> Located:
    """Decide which file of the workspace holds the node to grade.

    Args:
        ws: The workspace from ``open_submission``.

    Returns:
        The decision, with every candidate and why it was or was not chosen.
    """
    pkg_dirs = _package_dirs(ws)
    py_files = [f for f in ws.files if f.endswith(".py")]
    mods = [_parse(ws.root, f, _module_name(f, pkg_dirs)) for f in py_files]
    _find_nodes(mods)
    entry_modules = _entry_point_modules(ws)
    by_module = {m.module: m for m in mods}
    pipeline_names = {p for m in mods for p in m.pipelines} | {"CylinderPipeline"}
    pipeline_mods = {m.module for m in mods if m.pipelines or m.functions}

    def has_pipeline(m: _Module) -> bool:
        return bool(m.pipelines or m.functions or m.imported & pipeline_names
                    or m.imported_modules & pipeline_mods)

    tier = [m for m in mods if m.nodes]
    weak = not tier
    if weak:
        tier = [m for m in mods if m.weak_nodes]

    def key(m: _Module) -> tuple:
        return (not has_pipeline(m), m.module not in entry_modules, len(m.path), m.path)

    ranked = sorted(tier, key=key)
    out = Located()
    chosen = ranked[0] if ranked else None
    if chosen is not None:
        out.graded_file = chosen.path
        out.module_name = chosen.module
        out.node_class = (chosen.nodes or chosen.weak_nodes)[0]
        out.reason = _reason(chosen, ranked, has_pipeline, entry_modules, weak)
        _pick_pipeline(out, chosen, mods, by_module)
        by_path = {m.path: m for m in mods}
        if out.pipeline_file in by_path and out.pipeline_file != chosen.path:
            out.pipeline_module = by_path[out.pipeline_file].module
        out.helper_modules = _helper_modules(chosen, by_module)
        out.import_roots = _import_roots(ws, pkg_dirs, chosen.path)
    else:
        out.import_roots = _import_roots(ws, pkg_dirs, None)
        out.nothing_gradable = _nothing(ws, mods, py_files)
        pipe = sorted((m for m in mods if m.pipelines), key=lambda m: (len(m.path), m.path))
        if pipe:
            out.pipeline_file, out.pipeline_class = pipe[0].path, pipe[0].pipelines[0]
    out.candidates = _candidates(mods, ranked, chosen, has_pipeline, entry_modules,
                                 out.pipeline_file)
    return out


# --- parsing -------------------------------------------------------------------------------


def _parse(root: Path, rel: str, module: str) -> _Module:
    """Parse one file; a file that is not UTF-8 or not valid Python becomes a problem."""
    m = _Module(rel, module)
    data = root.joinpath(*rel.split("/")).read_bytes()
    m.looks_like_node = b"PointCloud2" in data and b"Node" in data
    try:
        encoding, _ = tokenize.detect_encoding(io.BytesIO(data).readline)
        text = data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        m.problems.append(f"{rel}:{line}: not UTF-8 text ({exc.reason} at byte {exc.start})")
        return m
    except (SyntaxError, LookupError) as exc:
        m.problems.append(f"{rel}:1: bad source encoding declaration ({exc})")
        return m
    try:
        m.tree = ast.parse(text, filename=rel)
    except SyntaxError as exc:
        m.problems.append(f"{rel}:{exc.lineno or 1}: syntax error: {exc.msg}")
        return m
    except (ValueError, RecursionError, MemoryError) as exc:
        m.problems.append(f"{rel}:1: cannot be parsed: {type(exc).__name__}: {exc}")
        return m
    _scan_imports(m)
    for node in m.tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and (
            node.name in PIPELINE_METHODS
        ):
            m.functions.append(node.name)
        if isinstance(node, ast.ClassDef):
            methods = {b.name for b in node.body
                       if isinstance(b, (ast.FunctionDef, ast.AsyncFunctionDef))}
            hits = methods & set(PIPELINE_METHODS)
            if len(hits) >= 2 or node.name == "CylinderPipeline" or (
                "pipeline" in node.name.lower() and hits
            ):
                m.pipelines.append(node.name)
    return m


def _dotted(expr: ast.AST) -> str | None:
    """Return ``a.b.c`` for a Name/Attribute chain, else None."""
    parts = []
    while isinstance(expr, ast.Attribute):
        parts.append(expr.attr)
        expr = expr.value
    if isinstance(expr, ast.Name):
        parts.append(expr.id)
        return ".".join(reversed(parts))
    return None


def _scan_imports(m: _Module) -> None:
    """Record classes, imported names and modules, and the aliases of Node and PointCloud2."""
    assert m.tree is not None
    package = m.module.rsplit(".", 1)[0] if "." in m.module else ""
    # One walk per file: this is most of locate's time on big submissions.
    for node in ast.walk(m.tree):
        if isinstance(node, ast.ClassDef):
            m.classes.append(node)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                # Relative import: resolve against this module's package.
                up = package.split(".") if package else []
                up = up[: len(up) - (node.level - 1)] if node.level > 1 else up
                base = ".".join([*up, base] if base else up)
            m.imported_modules.add(base)
            for a in node.names:
                local = a.asname or a.name
                m.imported.add(a.name)
                m.imported_modules.add(f"{base}.{a.name}" if base else a.name)
                if a.name == "Node":
                    m.node_aliases.add(local)
                if a.name == "PointCloud2":
                    m.pc2_aliases.add(local)
        elif isinstance(node, ast.Import):
            for a in node.names:
                m.imported_modules.add(a.name)
        elif isinstance(node, ast.Assign) and len(node.targets) == 1:
            target, value = _dotted(node.targets[0]), _dotted(node.value)
            if target and value and value.rsplit(".", 1)[-1] == "Node":
                m.node_aliases.add(target)
            if target and value and value.rsplit(".", 1)[-1] == "PointCloud2":
                m.pc2_aliases.add(target)


def _find_nodes(mods: list[_Module]) -> None:
    """Mark Node subclasses (also through other Node subclasses, across files)."""
    classes = [(m, c) for m in mods for c in m.classes]
    node_like: set[str] = set()
    changed = True
    while changed:
        changed = False
        for m, c in classes:
            if c.name in node_like:
                continue
            for b in c.bases:
                d = _dotted(b) or ""
                last = d.rsplit(".", 1)[-1]
                if d in m.node_aliases or last == "Node" or last in node_like:
                    node_like.add(c.name)
                    changed = True
                    break
    for m, c in classes:
        if c.name not in node_like:
            continue
        subs = _subscriptions(c, m.pc2_aliases)
        if "PointCloud2" in subs:
            m.nodes.append(c.name)
        elif subs:
            m.weak_nodes.append(c.name)
        else:
            m.bare_nodes.append(c.name)


def _subscriptions(cls: ast.ClassDef, pc2_aliases: set[str]) -> set[str]:
    """Return the message types of ``create_subscription`` calls in a class ('?' if unknown)."""
    found: set[str] = set()
    for node in ast.walk(cls):
        if not isinstance(node, ast.Call):
            continue
        name = _dotted(node.func) or ""
        if name.rsplit(".", 1)[-1] != "create_subscription":
            continue
        arg = node.args[0] if node.args else next(
            (k.value for k in node.keywords if k.arg == "msg_type"), None)
        d = _dotted(arg) if arg is not None else None
        if d is not None and (d in pc2_aliases or d.rsplit(".", 1)[-1] == "PointCloud2"):
            found.add("PointCloud2")
        else:
            found.add(d or "?")
    return found


# --- packages and import names ------------------------------------------------------------


def _package_dirs(ws: Workspace) -> set[str]:
    """Return relative folders that are Python packages after ``colcon build``.

    A folder is a package when it has an ``__init__.py``, or when it sits in a ROS package
    folder (``package.xml`` or ``setup.py``) and is named like that folder or its package.
    """
    files = set(ws.files)
    dirs = {str(PurePosixPath(f).parent) for f in files}
    pkgs = {str(PurePosixPath(f).parent) for f in files
            if PurePosixPath(f).name == "__init__.py"}
    for d in list(dirs) + [""]:
        prefix = f"{d}/" if d and d != "." else ""
        if f"{prefix}package.xml" in files or f"{prefix}setup.py" in files:
            names = {PurePosixPath(d).name} if d and d != "." else set()
            names |= _declared_names(ws.root, prefix)
            for n in names:
                sub = f"{prefix}{n}"
                if any(f.startswith(sub + "/") and f.count("/") == sub.count("/") + 1
                       and f.endswith(".py") for f in files):
                    pkgs.add(sub)
    pkgs.discard(".")
    pkgs.discard("")
    return pkgs


def _declared_names(root: Path, prefix: str) -> set[str]:
    """Return the package names declared in package.xml ``<name>`` and setup.py."""
    names: set[str] = set()
    xml = root / prefix / "package.xml"
    if xml.is_file():
        hit = re.search(r"<name>\s*([\w.-]+)\s*</name>", xml.read_text("utf-8", "replace"))
        if hit:
            names.add(hit.group(1))
    setup = root / prefix / "setup.py"
    if setup.is_file():
        hit = re.search(r"package_name\s*=\s*['\"]([\w.-]+)['\"]",
                        setup.read_text("utf-8", "replace"))
        if hit:
            names.add(hit.group(1))
    return names


def _module_name(rel: str, pkg_dirs: set[str]) -> str:
    """Return the dotted import name of REL given the package folders."""
    p = PurePosixPath(rel)
    parts = [p.stem]
    d = p.parent
    while str(d) in pkg_dirs:
        parts.append(d.name)
        d = d.parent
    return ".".join(reversed(parts))


def _import_root_of(rel: str, pkg_dirs: set[str]) -> PurePosixPath:
    """Return the folder from which REL imports under its dotted name."""
    d = PurePosixPath(rel).parent
    while str(d) in pkg_dirs:
        d = d.parent
    return d


def _import_roots(ws: Workspace, pkg_dirs: set[str], graded: str | None) -> list[Path]:
    """Return absolute sys.path entries: the graded file's root and folder, then the others."""
    roots: list[PurePosixPath] = []
    if graded is not None:
        roots.append(_import_root_of(graded, pkg_dirs))
        roots.append(PurePosixPath(graded).parent)
    tops = sorted({str(PurePosixPath(d).parent) for d in pkg_dirs
                   if str(PurePosixPath(d).parent) not in pkg_dirs})
    roots.extend(PurePosixPath(t) for t in tops)
    out: list[Path] = []
    for r in roots:
        path = ws.root if str(r) in ("", ".") else ws.root.joinpath(*r.parts)
        if path not in out:
            out.append(path)
    return out


def _entry_point_modules(ws: Workspace) -> set[str]:
    """Return modules named by console_scripts in setup.py / setup.cfg files."""
    mods: set[str] = set()
    for f in ws.files:
        name = PurePosixPath(f).name
        path = ws.root.joinpath(*f.split("/"))
        if name == "setup.py":
            text = path.read_text("utf-8", "replace")
            try:
                tree = ast.parse(text)
            except (SyntaxError, ValueError):
                continue
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and isinstance(node.value, str):
                    mods.update(_ENTRY.findall(node.value))
        elif name == "setup.cfg":
            cfg = configparser.ConfigParser()
            try:
                cfg.read_string(path.read_text("utf-8", "replace"))
                mods.update(_ENTRY.findall(cfg.get("options.entry_points", "console_scripts")))
            except (configparser.Error, KeyError):
                continue
    return mods


# --- decisions and words --------------------------------------------------------------------


def _pick_pipeline(out: Located, chosen: _Module, mods: list[_Module],
                   by_module: dict[str, _Module]) -> None:
    """Fill the pipeline fields: the node's own module, then what it imports, then any."""
    if chosen.pipelines:
        out.pipeline_file, out.pipeline_class = chosen.path, chosen.pipelines[0]
        return
    for name in sorted(chosen.imported_modules):
        m = by_module.get(name) or by_module.get(name.rsplit(".", 1)[0])
        if m is not None and m is not chosen and (m.pipelines or m.functions):
            out.pipeline_file = m.path
            if m.pipelines:
                out.pipeline_class = m.pipelines[0]
            else:
                out.pipeline_functions = list(m.functions)
            return
    if chosen.functions:
        out.pipeline_file, out.pipeline_functions = chosen.path, list(chosen.functions)
        return
    others = sorted((m for m in mods if m.pipelines), key=lambda m: (len(m.path), m.path))
    if others:
        out.pipeline_file, out.pipeline_class = others[0].path, others[0].pipelines[0]


def _helper_modules(chosen: _Module, by_module: dict[str, _Module],
                    ) -> list[tuple[str, str, list[str]]]:
    """Modules of the submission the node imports (``from .pipeline import X``, ``from . import
    pipeline``, ``import pkg.pipeline``) that define skeleton helpers at module level."""
    out = []
    for name in sorted(chosen.imported_modules):
        m = by_module.get(name)
        if m is not None and m is not chosen and m.functions and all(
                m.module != o[0] for o in out):
            out.append((m.module, m.path, list(m.functions)))
    return out


def _reason(chosen: _Module, ranked: list[_Module], has_pipeline, entry_modules: set[str],
            weak: bool) -> str:
    """Say in one sentence why CHOSEN won."""
    cls = (chosen.nodes or chosen.weak_nodes)[0]
    what = (f"{chosen.path} defines {cls}, a Node that subscribes to a PointCloud2"
            if not weak else
            f"{chosen.path} defines {cls}, a Node with a subscription whose type was not "
            f"recognised as PointCloud2 (no file subscribes to PointCloud2 explicitly)")
    if len(ranked) == 1:
        return what + "; it is the only such file."
    runner = ranked[1]
    if has_pipeline(chosen) and not has_pipeline(runner):
        why = "it also defines or imports the pipeline"
    elif (chosen.module in entry_modules) and runner.module not in entry_modules:
        why = "setup.py names it as a console_scripts entry point"
    elif len(chosen.path) < len(runner.path):
        why = "its path is the shortest"
    else:
        why = "it comes first alphabetically"
    return f"{what}; of {len(ranked)} such files it was chosen because {why}."


def _candidates(mods: list[_Module], ranked: list[_Module], chosen: _Module | None,
                has_pipeline, entry_modules: set[str], pipeline_file: str | None) -> list[dict]:
    """Describe every file that defines a node or a pipeline, or could not be parsed."""
    out = []
    for m in sorted(mods, key=lambda m: m.path):
        if not (m.nodes or m.weak_nodes or m.bare_nodes or m.pipelines or m.functions
                or m.problems):
            continue
        classes = ([f"{c} (Node, subscribes to PointCloud2)" for c in m.nodes]
                   + [f"{c} (Node, subscription of another type)" for c in m.weak_nodes]
                   + [f"{c} (Node, no subscription)" for c in m.bare_nodes]
                   + [f"{c} (pipeline)" for c in m.pipelines])
        if m is chosen:
            kind, why = "node", "chosen"
        elif m.problems:
            kind = "unparseable"
            why = "not considered: " + m.problems[0].split(": ", 1)[1]
        elif m in ranked:
            kind = "node"
            why = ("not chosen: " + _lost(m, chosen, has_pipeline, entry_modules)
                   if chosen else "not chosen")
        elif m.nodes or m.weak_nodes:
            kind, why = "node", "not chosen: another file subscribes to PointCloud2 explicitly"
        elif m.bare_nodes:
            kind, why = "node", "not chosen: its Node creates no subscription"
        elif chosen is not None and m.path == pipeline_file:
            kind, why = "pipeline", "holds the pipeline used for the chosen node"
        else:
            kind, why = "pipeline", "pipeline only (no Node)"
        out.append({
            "file": m.path, "module": m.module, "kind": kind, "classes": classes,
            "functions": list(m.functions), "chosen": m is chosen, "why": why,
            "problems": list(m.problems),
        })
    return out


def _lost(m: _Module, chosen: _Module, has_pipeline, entry_modules: set[str]) -> str:
    """Say why M lost to CHOSEN."""
    if has_pipeline(chosen) and not has_pipeline(m):
        return f"{chosen.path} also defines or imports the pipeline and this file does not"
    if chosen.module in entry_modules and m.module not in entry_modules:
        return f"setup.py names {chosen.module} as an entry point, not this file"
    if len(chosen.path) < len(m.path):
        return f"{chosen.path} has a shorter path"
    return f"{chosen.path} comes first alphabetically"


def _listing(items: list[str], limit: int = 8) -> str:
    """Join up to LIMIT items, saying how many more there are."""
    shown = ", ".join(items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


def _nothing(ws: Workspace, mods: list[_Module], py_files: list[str]) -> str:
    """Explain specifically why there is no node to grade."""
    if not py_files:
        kept = f"kept {len(ws.files)} files" + (f": {_listing(ws.files)}" if ws.files else "")
        skipped = (f"; skipped {_listing([f'{p} ({why})' for p, why in ws.skipped], 5)}"
                   if ws.skipped else "")
        return f"the submission contains no Python files ({kept}{skipped})."
    text = ("no Python file defines a ROS 2 Node that subscribes to a PointCloud2; "
            f"found {len(py_files)} .py file{'s' if len(py_files) != 1 else ''}: "
            f"{_listing(sorted(py_files))}.")
    extra = []
    for m in mods:
        if m.problems and m.looks_like_node:
            extra.append(f"{m.path} mentions Node and PointCloud2 but could not be parsed "
                         f"({m.problems[0].split(': ', 1)[1]})")
        elif m.problems:
            extra.append(f"{m.path} could not be parsed ({m.problems[0].split(': ', 1)[1]})")
        for c in m.bare_nodes:
            extra.append(f"{c} in {m.path} is a Node but creates no subscription")
        for c in m.pipelines:
            extra.append(f"{c} in {m.path} looks like the pipeline, but no node runs it")
        if m.functions and not m.pipelines:
            extra.append(f"{m.path} has pipeline functions ({', '.join(m.functions)}) "
                         f"but no node")
    if extra:
        # File and class names are kept as written (no capitalisation).
        text += " " + "; ".join(extra[:6]) + "."
    return text
