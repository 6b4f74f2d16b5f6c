"""The scan itself: every import, aliased attribute use and dynamic import, checked against rules."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ast_grep_py import SgRoot

from grader.scan import ScanError
from grader.scan.dynamic import collect_constants, dotted_name, resolve_string
from grader.scan.findings import Finding, ScanReport, read_source
from grader.scan.imports import ImportedName, extract_imports
from grader.scan.rules import Rule, RuleSet, load_rules

# Folders that hold copies or third-party code, never the student's own sources.
SKIP_DIRS = {"__pycache__", "site-packages", "dist-packages", "node_modules", "venv", ".venv"}
# colcon's output folders, skipped only beside a ``src`` folder (a workspace root)
COLCON_DIRS = {"build", "install", "log"}
MAX_FILE_BYTES = 5 * 1024 * 1024
# an exec'd string may itself exec a string; stop somewhere
_MAX_NESTING = 3
_BUILTINS = {"__import__", "exec", "eval", "compile", "getattr"}


def discover(root: Path) -> list[Path]:
    """Return the ``.py`` files of a submission folder, sorted, skipping copies and symlinks.

    Args:
        root: The submission folder.

    Returns:
        Absolute paths.
    """
    out: list[Path] = []
    for here, dirs, files in os.walk(root):
        base = Path(here)
        colcon = "src" in dirs
        dirs[:] = sorted(
            d
            for d in dirs
            if not d.startswith(".")
            and d not in SKIP_DIRS
            and not (colcon and d in COLCON_DIRS)
            and not (base / d).is_symlink()
        )
        out += [base / f for f in files if f.endswith(".py") and not (base / f).is_symlink()]
    return sorted(out)


class _FileScan:
    """The scan of one file's text (also used for strings handed to exec)."""

    def __init__(self, rules: RuleSet, rel: str, lines: list[str]) -> None:
        self.rules = rules
        self.rel = rel
        self.lines = lines
        self.findings: list[Finding] = []

    def line_text(self, line: int) -> str:
        return self.lines[line].strip() if 0 <= line < len(self.lines) else ""

    def add(
        self,
        rule_id: str,
        severity: str,
        message: str,
        line: int,
        column: int,
        module: str | None,
        kind: str,
    ) -> None:
        self.findings.append(
            Finding(
                rule_id,
                severity,
                self.rel,
                line + 1,
                column + 1,
                self.line_text(line),
                message,
                module,
                kind,
            )
        )

    def add_rule(
        self, rule: Rule, line: int, column: int, module: str, kind: str, note: str = ""
    ) -> None:
        self.add(rule.id, rule.severity, rule.message + note, line, column, module, kind)

    # -- the analysis ----------------------------------------------------------------------

    def run(
        self,
        segments: list[tuple[Any, int, int]],
        aliases: dict[str, set[str]] | None = None,
        at: tuple[int, int] | None = None,
        depth: int = 0,
    ) -> None:
        """Scan segments ``(root, line_offset, column_offset)``; ``at`` pins every finding to
        one place (the exec call whose string is being scanned)."""
        roots = [s[0] for s in segments]
        imports: list[ImportedName] = []
        for root, dl, dc in segments:
            imports += extract_imports(root, dl, dc)
        aliases = {k: set(v) for k, v in (aliases or {}).items()}
        for imp in imports:
            if imp.bound and not imp.level:
                aliases.setdefault(imp.bound, set()).add(imp.target)
        constants = collect_constants(roots)
        for root, _, _ in segments:
            self._bind_assignments(root, aliases, constants)

        def where(node: Any, dl: int, dc: int) -> tuple[int, int]:
            if at is not None:
                return at
            start = node.range().start
            return start.line + dl, start.column + dc

        for imp in imports:
            self._check_import(imp, at)
        for root, dl, dc in segments:
            for node in root.find_all(kind="attribute"):
                self._check_attribute(node, aliases, where(node, dl, dc))
            for node in root.find_all(kind="call"):
                self._check_call(node, aliases, constants, where(node, dl, dc), depth)
            for rule in self.rules.rules:
                for pattern in rule.ast_grep:
                    for node in root.find_all(**pattern):
                        self.add_rule(rule, *where(node, dl, dc), module=None, kind="pattern")

    def _bind_assignments(
        self, root: Any, aliases: dict[str, set[str]], constants: dict[str, str]
    ) -> None:
        # ``sp = scipy.spatial`` and ``sp = importlib.import_module("scipy.spatial")`` make
        # ``sp`` another alias
        for node in root.find_all(kind="assignment"):
            left, right = node.field("left"), node.field("right")
            if left is None or right is None or left.kind() != "identifier":
                continue
            targets: set[str] = set()
            chain = dotted_name(right)
            if chain is not None:
                targets = self._resolve(chain, aliases)
            elif right.kind() == "call":
                func = dotted_name(right.field("function"))
                rule = self.rules.dynamic_rule(self._callee(func, aliases)) if func else None
                if rule is not None and rule.kind == "import":
                    module = self._first_arg_string(right, constants)
                    if module and not module.startswith("."):
                        # __import__("a.b") returns the top package unless fromlist is given
                        callee = self._callee(func, aliases)
                        if callee.endswith("__import__") and not self._fromlist(right, constants):
                            module = module.split(".", 1)[0]
                        targets = {module}
            if targets:
                aliases.setdefault(left.text(), set()).update(targets)

    @staticmethod
    def _resolve(chain: str, aliases: dict[str, set[str]]) -> set[str]:
        head, _, rest = chain.partition(".")
        return {f"{t}.{rest}" if rest else t for t in aliases.get(head, ())}

    def _callee(self, func: str, aliases: dict[str, set[str]]) -> str:
        resolved = sorted(self._resolve(func, aliases))
        if resolved:
            return resolved[0]
        return func

    def _first_arg_string(self, call: Any, constants: dict[str, str]) -> str | None:
        args = call.field("arguments")
        if args is None:
            return None
        for child in args.children():
            if not child.is_named() or child.kind() == "comment":
                continue
            if child.kind() == "keyword_argument":
                name = child.field("name")
                if name is not None and name.text() in ("name", "source", "object"):
                    return resolve_string(child.field("value"), constants)
                continue
            return resolve_string(child, constants)
        return None

    def _check_import(self, imp: ImportedName, at: tuple[int, int] | None) -> None:
        if imp.level:
            return  # the student's own package
        line, column = at if at is not None else (imp.line, imp.column)
        if imp.name == "*":
            rule = self.rules.match(imp.module)
            if rule is not None:
                self.add_rule(rule, line, column, imp.module, "import")
            elif self.rules.covers_module(imp.module):
                # the rule about this very module (cv2's allow-list), not a narrower one
                covering = [r for r in self.rules.rules if r.covers_module(imp.module)]
                owner = next((r for r in covering if imp.module in r.modules), covering[0])
                self.add(
                    owner.id,
                    "review",
                    f"'from {imp.module} import *' hides which names are used. " + owner.message,
                    line,
                    column,
                    imp.module,
                    "import",
                )
            return
        # ``import a.b.c`` runs a, a.b and a.b.c; the deepest banned one is the evidence
        rule = self.rules.match(imp.qualname)
        if rule is not None:
            self.add_rule(rule, line, column, imp.qualname, "import")

    def _check_attribute(
        self, node: Any, aliases: dict[str, set[str]], pos: tuple[int, int]
    ) -> None:
        parent = node.parent()
        if parent is not None and parent.kind() == "attribute" and parent.field("object") == node:
            return  # only the longest chain, once
        chain = dotted_name(node)
        if chain is None:
            # ``a.b(x).c``: the inner chain is reached on its own
            return
        for qualname in sorted(self._resolve(chain, aliases)):
            rule = self.rules.match(qualname)
            if rule is not None:
                self.add_rule(rule, *pos, module=qualname, kind="attribute")
                return

    def _check_call(
        self,
        node: Any,
        aliases: dict[str, set[str]],
        constants: dict[str, str],
        pos: tuple[int, int],
        depth: int,
    ) -> None:
        func = dotted_name(node.field("function"))
        if func is None:
            return
        if func in _BUILTINS and func not in aliases:
            callee = func
        else:
            callee = self._callee(func, aliases)
        dyn = self.rules.dynamic_rule(callee)
        if dyn is None:
            return
        expr = " ".join(node.text().split())
        if len(expr) > 200:
            expr = expr[:197] + "..."
        value = self._first_arg_string(node, constants)
        if dyn.kind == "import":
            self._dynamic_import(node, dyn, value, expr, constants, pos)
        elif dyn.kind == "code":
            what = (
                " The code is a string the scan could read."
                if value is not None
                else (" The code is computed.")
            )
            self.add(dyn.id, dyn.severity, f"{dyn.message}{what} [{expr}]", *pos, None, "dynamic")
            if value is not None and depth < _MAX_NESTING:
                inner = SgRoot(value, "python").root()
                self.run([(inner, 0, 0)], aliases, at=pos, depth=depth + 1)
        elif dyn.kind == "getattr":
            self._dynamic_getattr(node, dyn, expr, aliases, constants, pos)

    def _dynamic_import(self, node: Any, dyn: Any, value: str | None, expr: str,
                        constants: dict[str, str], pos: tuple[int, int]) -> None:
        """``importlib.import_module(...)`` and the like: the banned module it names, or a
        note that the scan could not tell which."""
        modules = []
        if value:
            package = self._keyword_string(node, "package", constants)
            if value.startswith(".") and package:
                value = _relative(value, package)
            modules.append(value)
            for extra in self._fromlist(node, constants):
                modules.append(f"{value}.{extra}")
        hit = False
        for module in modules:
            rule = self.rules.match(module)
            if rule is not None and rule.severity == "banned":
                self.add_rule(
                    rule,
                    *pos,
                    module=module,
                    kind="dynamic",
                    note=f" (imported dynamically: {expr})",
                )
                hit = True
        if not hit:
            what = f" Resolved to '{value}'." if value else " The name is computed."
            self.add(
                dyn.id, dyn.severity, f"{dyn.message}{what} [{expr}]", *pos, value, "dynamic"
            )

    def _dynamic_getattr(self, node: Any, dyn: Any, expr: str, aliases: dict[str, set[str]],
                         constants: dict[str, str], pos: tuple[int, int]) -> None:
        """``getattr(module, "name")``: the banned attribute it reads, by rule or by module."""
        args = [c for c in node.field("arguments").children() if c.is_named()]
        if len(args) < 2:
            return
        base = dotted_name(args[0])
        if base is None:
            return
        for qualname in sorted(self._resolve(base, aliases)):
            name = resolve_string(args[1], constants)
            if name is not None:
                rule = self.rules.match(f"{qualname}.{name}")
                if rule is not None:
                    self.add_rule(
                        rule,
                        *pos,
                        module=f"{qualname}.{name}",
                        kind="dynamic",
                        note=f" (looked up by name: {expr})",
                    )
                    return
            elif self.rules.covers_module(qualname):
                self.add(
                    dyn.id, dyn.severity, f"{dyn.message} [{expr}]", *pos, qualname, "dynamic"
                )
                return

    def _keyword_string(self, call: Any, key: str, constants: dict[str, str]) -> str | None:
        for child in call.field("arguments").children():
            if child.kind() == "keyword_argument" and child.field("name").text() == key:
                return resolve_string(child.field("value"), constants)
        positional = [
            c
            for c in call.field("arguments").children()
            if c.is_named() and c.kind() not in ("keyword_argument", "comment")
        ]
        if key == "package" and len(positional) >= 2:
            return resolve_string(positional[1], constants)
        return None

    def _fromlist(self, call: Any, constants: dict[str, str]) -> list[str]:
        for child in call.field("arguments").children():
            if child.kind() == "keyword_argument" and child.field("name").text() == "fromlist":
                value = child.field("value")
                if value is not None and value.kind() in ("list", "tuple"):
                    names = [resolve_string(c, constants) for c in value.children() if c.is_named()]
                    return [n for n in names if n]
        return []


def _relative(name: str, package: str) -> str:
    level = len(name) - len(name.lstrip("."))
    base = package.split(".")
    base = base[: len(base) - (level - 1)] if level > 1 else base
    rest = name[level:]
    return ".".join(base + ([rest] if rest else []))


def _syntax_error(text: str, rel: str, lines: list[str]) -> Finding | None:
    try:
        compile(text, rel, "exec", dont_inherit=True)
    except SyntaxError as exc:
        line = exc.lineno or 1
        column = exc.offset or 1
        message = f"{type(exc).__name__}: {exc.msg}"
        source = lines[line - 1].strip() if 0 < line <= len(lines) else ""
        return Finding(
            "syntax-error", "review", rel, line, max(column, 1), source, message, None, "syntax"
        )
    except (ValueError, MemoryError, RecursionError) as exc:  # null bytes, absurd nesting
        return Finding(
            "syntax-error", "review", rel, 1, 1, "", f"{type(exc).__name__}: {exc}", None, "syntax"
        )
    return None


def _error_lines(tree: Any, syntax: Finding | None) -> list[int]:
    lines: set[int] = set()
    for node in tree.find_all(kind="ERROR"):
        rng = node.range()
        lines.update(range(rng.start.line, rng.end.line + 1))
    if syntax is not None:
        lines.add(syntax.line - 1)
    # the inside of a multi-line string is text, not code, even next to a syntax error
    for node in tree.find_all(kind="string"):
        rng = node.range()
        lines.difference_update(range(rng.start.line + 1, rng.end.line + 1))
    return sorted(lines)


def scan_text(text: str, rel: str, rules: RuleSet) -> tuple[list[Finding], Finding | None]:
    """Scan one file's text.

    Args:
        text: The source.
        rel: Its relative posix path (for the findings).
        rules: The rules.

    Returns:
        (findings, syntax_error or None).
    """
    lines = text.splitlines()
    syntax = _syntax_error(text, rel, lines)
    tree = SgRoot(text, "python").root()
    segments: list[tuple[Any, int, int]] = [(tree, 0, 0)]
    # The tree-sitter parser recovers from errors but may swallow whole statements into an
    # ERROR node; re-parse each line it touched on its own so an import there is still seen.
    for index in _error_lines(tree, syntax):
        if index >= len(lines):
            continue
        stripped = lines[index].lstrip()
        if not stripped:
            continue
        segments.append(
            (SgRoot(stripped, "python").root(), index, len(lines[index]) - len(stripped))
        )
    scan = _FileScan(rules, rel, lines)
    scan.run(segments)
    unique = {(f.line, f.column, f.rule_id, f.module, f.kind): f for f in scan.findings}
    # a finding seen both in the full tree and in a re-parsed line keeps one copy
    by_line: dict[tuple[int, str, str | None], Finding] = {}
    for f in sorted(unique.values(), key=Finding.sort_key):
        by_line.setdefault((f.line, f.rule_id, f.module), f)
    return sorted(by_line.values(), key=Finding.sort_key), syntax


def scan_paths(root: Path, files: list[Path] | None, rules_path: Path | None) -> ScanReport:
    """Scan a submission's Python files for banned libraries.

    Args:
        root: The submission folder; findings name files relative to it.
        files: The files to scan (absolute or relative to ``root``); None for every ``.py``
            file below ``root`` (see :func:`discover`).
        rules_path: The ``scan.yaml``; None for the assignment's default.

    Returns:
        The report, in deterministic order (file, line, column, rule).

    Raises:
        ScanError: The rules are invalid or ``root`` is not a folder.
    """
    rules = load_rules(rules_path)
    root = Path(root).resolve()
    if not root.is_dir():
        raise ScanError(f"submission folder {root} does not exist")
    paths = (
        discover(root)
        if files is None
        else [(root / f) if not Path(f).is_absolute() else Path(f) for f in files]
    )
    report = ScanReport(root=str(root), rules=rules.source)
    for path in sorted(set(paths)):
        try:
            rel = path.resolve().relative_to(root).as_posix()
        except ValueError:
            rel = path.as_posix()
        try:
            size = path.stat().st_size
            if size > MAX_FILE_BYTES:
                report.skipped.append(
                    Finding(
                        "scan-skipped",
                        "review",
                        rel,
                        1,
                        1,
                        "",
                        f"File of {size} bytes is too large to scan; a TA will look at it.",
                        None,
                        "skipped",
                    )
                )
                continue
            text, clean = read_source(path)
        except OSError as exc:
            report.skipped.append(
                Finding(
                    "scan-skipped",
                    "review",
                    rel,
                    1,
                    1,
                    "",
                    f"Could not read the file: {exc}",
                    None,
                    "skipped",
                )
            )
            continue
        if not clean:
            report.decode_errors.append(rel)
        findings, syntax = scan_text(text, rel, rules)
        report.files_scanned += 1
        report.findings += findings
        if syntax is not None:
            report.syntax_errors.append(syntax)
    report.findings.sort(key=Finding.sort_key)
    report.syntax_errors.sort(key=Finding.sort_key)
    report.decode_errors.sort()
    return report
