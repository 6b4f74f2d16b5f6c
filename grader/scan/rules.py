"""The scan rules, loaded from a rubric's ``scan.yaml`` (the single source of truth)."""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from ast_grep_py import SgRoot

from grader.scan import ScanError
from grader.yamlfile import load_yaml

SEVERITIES = ("banned", "review")
DYNAMIC_KINDS = ("import", "code", "getattr")

_RULE_KEYS = {"id", "severity", "message", "modules", "names", "allow", "ast_grep", "guard"}
_DYNAMIC_KEYS = {"id", "severity", "message", "kind", "calls"}


@dataclass(frozen=True)
class Rule:
    """One library rule.

    A qualified name (``scipy.spatial.ConvexHull``) matches when it is one of ``names`` or lies
    beneath one, or lies at or beneath one of ``modules``. A module with an ``allow`` list is
    not banned as a whole: importing the module itself is fine, and so is any attribute whose
    first component below the module matches an ``allow`` glob (``cKDTree``, ``COLOR_*``).
    """

    id: str
    severity: str
    message: str
    modules: tuple[str, ...] = ()
    names: tuple[str, ...] = ()
    allow: tuple[str, ...] = ()
    ast_grep: tuple[dict[str, Any], ...] = ()
    guard: bool = False

    def matches(self, qualname: str) -> bool:
        """Return whether the fully qualified name ``qualname`` falls under this rule.

        Args:
            qualname: A dotted name such as ``cv2.findContours`` or ``open3d.geometry``.

        Returns:
            True when the rule applies.
        """
        for name in self.names:
            if qualname == name or qualname.startswith(name + "."):
                return True
        for module in self.modules:
            if qualname != module and not qualname.startswith(module + "."):
                continue
            if not self.allow:
                return True
            if qualname == module:
                continue
            rest = qualname[len(module) + 1 :]
            if not self._allowed(rest):
                return True
        return False

    def _allowed(self, rest: str) -> bool:
        first = rest.split(".", 1)[0]
        for pattern in self.allow:
            if rest == pattern or rest.startswith(pattern + "."):
                return True
            if fnmatch.fnmatchcase(first, pattern):
                return True
        return False

    def covers_module(self, qualname: str) -> bool:
        """Return whether ``qualname`` is at, above or beneath a module this rule talks about.

        Used to decide that ``getattr(mod, name)`` with an unknown ``name`` deserves a look.
        """
        for module in self.modules + self.names:
            if (
                qualname == module
                or module.startswith(qualname + ".")
                or qualname.startswith(module + ".")
            ):
                return True
        return False


@dataclass(frozen=True)
class DynamicRule:
    """How one family of dynamic calls is reported (``kind``: import, code or getattr)."""

    id: str
    severity: str
    message: str
    kind: str
    calls: tuple[str, ...]


@dataclass
class RuleSet:
    """Every rule of one ``scan.yaml``, in file order (the first matching rule wins)."""

    rules: list[Rule] = field(default_factory=list)
    dynamic: list[DynamicRule] = field(default_factory=list)
    source: str = ""

    def match(self, qualname: str) -> Rule | None:
        """Return the first rule that ``qualname`` falls under, or None."""
        for rule in self.rules:
            if rule.matches(qualname):
                return rule
        return None

    def covers_module(self, qualname: str) -> bool:
        """Return whether any rule talks about the module ``qualname``."""
        return any(rule.covers_module(qualname) for rule in self.rules)

    def dynamic_rule(self, call: str) -> DynamicRule | None:
        """Return the dynamic rule listing the called function ``call``, or None."""
        for rule in self.dynamic:
            if call in rule.calls:
                return rule
        return None

    def guard_modules(self) -> list[str]:
        """Return the modules the run-time import guard blocks.

        These are the modules of ``banned`` rules with no allow-list (a module with an
        allow-list such as ``cv2`` or ``scipy.spatial`` must stay importable), unless a rule
        says ``guard: false``.
        """
        return sorted({m for rule in self.rules if rule.guard for m in rule.modules})


def default_rules_path() -> Path:
    """Return the assignment's ``scan.yaml`` (installed copy first, then the source tree).

    Raises:
        ScanError: Neither copy exists.
    """
    here = Path(__file__).resolve().parent.parent
    for candidate in (
        here / "_data" / "rubrics" / "assignment1" / "scan.yaml",
        here.parent / "rubrics" / "assignment1" / "scan.yaml",
    ):
        if candidate.is_file():
            return candidate
    raise ScanError("no rubrics/assignment1/scan.yaml found beside the grader")


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise ScanError(f"{where}: expected a list of non-empty strings, got {value!r}")
    return tuple(value)


def _common(entry: Any, index: int, section: str, keys: set[str]) -> tuple[str, str, str]:
    if not isinstance(entry, dict):
        raise ScanError(f"{section}[{index}]: expected a mapping, got {entry!r}")
    unknown = set(entry) - keys
    if unknown:
        raise ScanError(f"{section}[{index}]: unknown keys {sorted(unknown)}")
    rule_id = entry.get("id")
    if not isinstance(rule_id, str) or not rule_id:
        raise ScanError(f"{section}[{index}]: every rule needs an 'id'")
    severity = entry.get("severity", "review" if section == "dynamic" else None)
    if severity not in SEVERITIES:
        raise ScanError(f"rule {rule_id}: severity must be one of {SEVERITIES}, got {severity!r}")
    message = entry.get("message")
    if not isinstance(message, str) or not message.strip():
        raise ScanError(f"rule {rule_id}: a 'message' for the student is required")
    return rule_id, severity, " ".join(message.split())


def parse_rules(data: Any, source: str = "") -> RuleSet:
    """Build a RuleSet from the parsed YAML document.

    Args:
        data: The document (a mapping with ``rules`` and optional ``dynamic``).
        source: Where it came from, for messages.

    Returns:
        The validated rules.

    Raises:
        ScanError: The document is not a valid rules file.
    """
    if not isinstance(data, dict) or not isinstance(data.get("rules"), list):
        raise ScanError(f"{source or 'scan rules'}: expected a mapping with a 'rules' list")
    seen: set[str] = set()
    rules: list[Rule] = []
    for index, entry in enumerate(data["rules"]):
        rule_id, severity, message = _common(entry, index, "rules", _RULE_KEYS)
        if rule_id in seen:
            raise ScanError(f"rule {rule_id}: duplicate id")
        seen.add(rule_id)
        modules = _strings(entry.get("modules"), f"rule {rule_id}.modules")
        names = _strings(entry.get("names"), f"rule {rule_id}.names")
        allow = _strings(entry.get("allow"), f"rule {rule_id}.allow")
        patterns = entry.get("ast_grep") or []
        if isinstance(patterns, (dict, str)):
            patterns = [patterns]
        if not isinstance(patterns, list):
            raise ScanError(f"rule {rule_id}.ast_grep: expected a rule mapping or a list")
        # a bare string is shorthand for {pattern: ...}
        patterns = [{"pattern": p} if isinstance(p, str) else p for p in patterns]
        if not all(isinstance(p, dict) and p for p in patterns):
            raise ScanError(f"rule {rule_id}.ast_grep: each entry must be a non-empty mapping")
        for pattern in patterns:
            try:
                SgRoot("x = 1\n", "python").root().find_all(**pattern)
            except Exception as exc:  # ast-grep raises plain exceptions for bad rules
                raise ScanError(f"rule {rule_id}.ast_grep: {pattern!r} is invalid: {exc}") from exc
        if not (modules or names or patterns):
            raise ScanError(f"rule {rule_id}: needs 'modules', 'names' or 'ast_grep'")
        guard = entry.get("guard", severity == "banned" and not allow)
        if not isinstance(guard, bool):
            raise ScanError(f"rule {rule_id}.guard: expected true or false")
        rules.append(
            Rule(rule_id, severity, message, modules, names, allow, tuple(patterns), guard)
        )
    dynamic: list[DynamicRule] = []
    for index, entry in enumerate(data.get("dynamic") or []):
        rule_id, severity, message = _common(entry, index, "dynamic", _DYNAMIC_KEYS)
        if rule_id in seen:
            raise ScanError(f"rule {rule_id}: duplicate id")
        seen.add(rule_id)
        kind = entry.get("kind")
        if kind not in DYNAMIC_KINDS:
            raise ScanError(f"rule {rule_id}: kind must be one of {DYNAMIC_KINDS}, got {kind!r}")
        calls = _strings(entry.get("calls"), f"rule {rule_id}.calls")
        if not calls:
            raise ScanError(f"rule {rule_id}: 'calls' lists the functions it watches")
        dynamic.append(DynamicRule(rule_id, severity, message, kind, calls))
    return RuleSet(rules, dynamic, source)


def load_rules(path: Path | None = None) -> RuleSet:
    """Load and validate a ``scan.yaml``.

    Args:
        path: The rules file; None for the assignment's default.

    Returns:
        The rules.

    Raises:
        ScanError: The file is missing, not YAML, or not a valid rules file.
    """
    path = Path(path) if path is not None else default_rules_path()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScanError(f"cannot read scan rules {path}: {exc}") from exc
    try:
        data = load_yaml(text)
    except yaml.YAMLError as exc:
        raise ScanError(f"scan rules {path} are not valid YAML: {exc}") from exc
    return parse_rules(data, str(path))


def banned_modules(path: Path | None = None) -> list[str]:
    """Return the module names the sandbox's import guard must block, from the same rules.

    Args:
        path: The rules file; None for the assignment's default.

    Returns:
        Sorted top-level or dotted module names (``open3d``, ``scipy.cluster``, ...).

    Raises:
        ScanError: The rules file is invalid.
    """
    return load_rules(path).guard_modules()
