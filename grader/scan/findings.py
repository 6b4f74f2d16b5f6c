"""What a scan finds: located findings, the scan's report, and reading a source file as text."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Finding:
    """One thing the scan found, located in the student's file."""

    rule_id: str
    severity: str  # "banned" or "review"
    file: str  # relative posix path
    line: int  # 1-based
    column: int  # 1-based
    text: str  # the source line, stripped
    message: str
    module: str | None = None  # the resolved module or name, when known
    kind: str = "import"  # import, attribute, dynamic, pattern, syntax, skipped, decode

    def sort_key(self) -> tuple[str, int, int, str, str]:
        """The report order: file, line, column, rule."""
        return (self.file, self.line, self.column, self.rule_id, self.module or "")

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data (the harness lists deducted and review findings)."""
        return asdict(self)


@dataclass
class ScanReport:
    """The result of a scan, JSON-able through :meth:`to_dict`."""

    root: str
    rules: str
    files_scanned: int = 0
    findings: list[Finding] = field(default_factory=list)
    syntax_errors: list[Finding] = field(default_factory=list)
    decode_errors: list[str] = field(default_factory=list)  # relative posix paths
    skipped: list[Finding] = field(default_factory=list)  # too large, unreadable

    @property
    def banned(self) -> list[Finding]:
        """Findings with severity ``banned``."""
        return [f for f in self.findings if f.severity == "banned"]

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data."""
        return {
            "root": self.root,
            "rules": self.rules,
            "files_scanned": self.files_scanned,
            "findings": [asdict(f) for f in self.findings],
            "syntax_errors": [asdict(f) for f in self.syntax_errors],
            "decode_errors": list(self.decode_errors),
            "skipped": [asdict(f) for f in self.skipped],
        }


def read_source(path: Path) -> tuple[str, bool]:
    """Read a source file as text.

    Args:
        path: The file.

    Returns:
        (text, decoded_cleanly). Bytes that are not UTF-8 become U+FFFD so the rest still scans.
    """
    data = path.read_bytes()
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8"), True
    except UnicodeDecodeError:
        return data.decode("utf-8", errors="replace"), False
