"""Import statements as data, and the submission files the graded entry file really imports."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ast_grep_py import SgRoot

from grader.scan.findings import Finding, ScanReport, read_source


@dataclass(frozen=True)
class ImportedName:
    """One name an import statement brings in.

    ``import a.b.c`` -> module ``a.b.c``, name None, bound ``a`` (to ``a``);
    ``import a.b as c`` -> bound ``c`` to ``a.b``; ``from a.b import x as y`` -> module ``a.b``,
    name ``x``, bound ``y`` to ``a.b.x``; ``from . import u`` -> level 1, module ``""``, name ``u``.
    """

    module: str  # the module part (without the leading dots of a relative import)
    name: str | None  # the name after ``from ... import``; None for ``import x``; "*" for star
    level: int  # leading dots of a relative import, 0 for absolute
    bound: str | None  # the local name it binds (None for a star import)
    target: str  # what the bound name refers to, fully qualified (relative: without dots)
    line: int  # 0-based, of the node naming it
    column: int  # 0-based

    @property
    def qualname(self) -> str:
        """The imported thing's dotted name (``module.name`` for a from-import)."""
        if self.name is None:
            return self.module
        return f"{self.module}.{self.name}" if self.module else self.name


def _dotted(node: Any) -> str:
    return ".".join(c.text() for c in node.children() if c.kind() == "identifier")


def extract_imports(root: Any, line_offset: int = 0, column_offset: int = 0) -> list[ImportedName]:
    """Return every name imported anywhere in a tree (inside functions, try blocks, ...).

    Args:
        root: An ast-grep root node.
        line_offset: Added to every line (when ``root`` is one re-parsed line of a file).
        column_offset: Added to every column.

    Returns:
        The imported names in source order.
    """
    out: list[ImportedName] = []

    def pos(node: Any) -> tuple[int, int]:
        start = node.range().start
        return start.line + line_offset, start.column + column_offset

    for stmt in root.find_all(kind="import_statement"):
        for child in stmt.children():
            if child.kind() == "dotted_name":
                module = _dotted(child)
                bound = module.split(".", 1)[0]
                out.append(ImportedName(module, None, 0, bound, bound, *pos(child)))
            elif child.kind() == "aliased_import":
                name, alias = child.field("name"), child.field("alias")
                if name is None or alias is None:
                    continue
                module = _dotted(name)
                out.append(ImportedName(module, None, 0, alias.text(), module, *pos(child)))
    for stmt in root.find_all(kind="import_from_statement"):
        source = stmt.field("module_name")
        if source is None:
            continue
        level, module = 0, ""
        if source.kind() == "relative_import":
            for part in source.children():
                if part.kind() == "import_prefix":
                    level = part.text().count(".")
                elif part.kind() == "dotted_name":
                    module = _dotted(part)
        else:
            module = _dotted(source)
        seen_import = False
        for child in stmt.children():
            if child.kind() == "import":
                seen_import = True
                continue
            if not seen_import:
                continue
            if child.kind() == "wildcard_import":
                out.append(ImportedName(module, "*", level, None, module, *pos(child)))
            elif child.kind() == "dotted_name":
                name = _dotted(child)
                target = f"{module}.{name}" if module else name
                out.append(ImportedName(module, name, level, name, target, *pos(child)))
            elif child.kind() == "aliased_import":
                name_node, alias = child.field("name"), child.field("alias")
                if name_node is None or alias is None:
                    continue
                name = _dotted(name_node)
                target = f"{module}.{name}" if module else name
                out.append(ImportedName(module, name, level, alias.text(), target, *pos(child)))
    out.sort(key=lambda i: (i.line, i.column))
    return out


def _module_files(base: Path, dotted: str) -> list[Path]:
    """Files executed by importing ``dotted`` below ``base``: each package ``__init__`` and the
    module itself (a ``.py`` file or a package's ``__init__.py``)."""
    parts = [p for p in dotted.split(".") if p]
    files: list[Path] = []
    here = base
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        pkg = here / part
        if pkg.is_dir():
            init = pkg / "__init__.py"
            if init.is_file():
                files.append(init)
            if last:
                return files
            here = pkg
            continue
        module = here / f"{part}.py"
        if last and module.is_file():
            return [*files, module]
        return []
    return files


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root)
    except ValueError:
        return False
    return True


def local_import_closure(
    root: Path, entry: Path, import_roots: list[Path], *, script_dir: bool = True
) -> list[Path]:
    """Return the submission's own ``.py`` files the entry file imports, transitively.

    Absolute imports are looked up in ``import_roots`` (and, with ``script_dir``, in each
    importing file's own folder, as ``python3 node.py`` would); relative imports against the
    importing file's package. ``import a.b.c`` also counts ``a/__init__.py`` and
    ``a/b/__init__.py``; ``from pkg import name`` counts ``pkg/name.py`` when it exists. Dynamic
    imports whose module name the scan can resolve are followed too. Files outside ``root`` are
    never included.

    Args:
        root: The submission folder.
        entry: The graded file (absolute, or relative to ``root``).
        import_roots: Folders on ``sys.path`` for the run (absolute, or relative to ``root``).
        script_dir: Also resolve absolute imports against the importing file's folder.

    Returns:
        Resolved absolute paths, the entry first, then the rest sorted.
    """

    root = Path(root).resolve()
    entry = (root / entry).resolve() if not Path(entry).is_absolute() else Path(entry).resolve()
    roots = [
        (root / r).resolve() if not Path(r).is_absolute() else Path(r).resolve()
        for r in import_roots
    ]
    seen: set[Path] = set()
    todo = [entry]
    while todo:
        path = todo.pop()
        if path in seen or not path.is_file():
            continue
        seen.add(path)
        text, _ = read_source(path)
        tree = SgRoot(text, "python").root()
        names = [(i.module, i.name, i.level) for i in extract_imports(tree)]
        names += [(m, None, 0) for m in _dynamic_modules(tree)]
        bases = list(roots) + ([path.parent] if script_dir else [])
        for module, name, level in names:
            found: list[Path] = []
            if level:
                base = path.parent
                for _ in range(level - 1):
                    base = base.parent
                found += _module_files(base, module) if module else []
                if name and name != "*":
                    found += _module_files(base, f"{module}.{name}" if module else name)
            else:
                for base in bases:
                    found += _module_files(base, module)
                    if name and name != "*":
                        found += _module_files(base, f"{module}.{name}")
            todo += [f.resolve() for f in found if _inside(f, root)]
    rest = sorted(p for p in seen if p != entry)
    return ([entry] if entry in seen else []) + rest


def _dynamic_modules(tree: Any) -> list[str]:
    from grader.scan.dynamic import collect_constants, dotted_name, resolve_string

    constants = collect_constants([tree])
    out: list[str] = []
    for call in tree.find_all(kind="call"):
        func = dotted_name(call.field("function"))
        if func not in ("importlib.import_module", "import_module", "__import__"):
            continue
        args = [c for c in call.field("arguments").children() if c.is_named()]
        if args and args[0].kind() != "keyword_argument":
            value = resolve_string(args[0], constants)
            if value and not value.startswith("."):
                out.append(value)
    return out


def split_by_closure(
    report: ScanReport, closure: list[Path]
) -> tuple[list[Finding], list[Finding]]:
    """Split findings into those that cost points and those the TA looks at.

    A ``banned`` finding in a file of the closure is deducted. Everything else goes to review:
    ``review`` findings anywhere, and ``banned`` findings in files the graded node never
    imports (a helper script, a test), re-labelled ``review`` with a note.

    Args:
        report: The scan.
        closure: Files from :func:`local_import_closure` (absolute, or relative to the
            report's root).

    Returns:
        (deducted, review), each in the report's order.
    """
    root = Path(report.root).resolve() if report.root else None
    wanted: set[str] = set()
    for path in closure:
        path = Path(path)
        if path.is_absolute() and root is not None:
            try:
                path = path.resolve().relative_to(root)
            except ValueError:
                continue
        wanted.add(path.as_posix())
    deducted: list[Finding] = []
    review: list[Finding] = []
    for finding in report.findings:
        if finding.severity == "banned" and finding.file in wanted:
            deducted.append(finding)
        elif finding.severity == "banned":
            note = " (This file is not imported by the graded node, so a TA will look at it.)"
            review.append(replace(finding, severity="review", message=finding.message + note))
        else:
            review.append(finding)
    return deducted, review
