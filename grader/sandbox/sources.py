"""The submission's source as the parent sees it: paths made relative, lines quoted, loops named."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from grader.evidence import StudentError

# A frame of faulthandler's dump (written on SIGUSR1 before a hung worker is killed).
_FAULT_LINE = re.compile(r'^\s*File "(.+)", line (\d+) in (.+)$')


class Sources:
    """Reads the submission's files (the workspace and its import roots) for error locations."""

    def __init__(self, workspace: Path, roots: list[Path]) -> None:
        """Args:
            workspace: The submission's workspace, resolved.
            roots: Its import roots, resolved (the workspace itself when none are named).
        """
        self.roots = [workspace, *roots]

    def rel(self, filename: str) -> str | None:
        """``filename`` relative to the root that holds it; None outside the submission."""
        try:
            real = Path(filename).resolve()
        except (OSError, ValueError):
            return None
        for r in self.roots:
            if real == r or r in real.parents:
                return str(real.relative_to(r))
        return None

    def _source(self, rel: str, line: int | None) -> bytes | None:
        # The bytes of the submission's file ``rel`` when a line of it is asked for (None: no
        # line, no such file in the submission, or unreadable).
        if not line:
            return None
        for r in self.roots:
            p = (r / rel).resolve()
            if p.is_file() and (p == r or r in p.parents):
                try:
                    return p.read_bytes()
                except OSError:
                    return None
        return None

    def line(self, rel: str, line: int | None) -> str | None:
        """The text of line ``line`` of ``rel`` (stripped, at most 500 characters), or None."""
        src = self._source(rel, line)
        if src is None:
            return None
        lines = src.decode("utf-8", errors="replace").splitlines()
        return lines[line - 1].strip()[:500] if 0 < line <= len(lines) else None

    def loop_header(self, rel: str, line: int | None) -> int | None:
        """The first line of the innermost for/while loop of ``rel`` that holds ``line``."""
        src = self._source(rel, line)
        if src is None:
            return None
        try:
            tree = ast.parse(src)
        except (SyntaxError, ValueError):
            return None
        best = None
        for node in ast.walk(tree):
            if isinstance(node, (ast.For, ast.While, ast.AsyncFor)):
                end = getattr(node, "end_lineno", None) or node.lineno
                if node.lineno <= line <= end and (best is None or node.lineno > best):
                    best = node.lineno
        return best

    def at_loop(self, err: StudentError) -> None:
        """Name the loop a hang was stopped in, not the line inside it: where a hang is
        interrupted is a matter of timing, the loop that never ends is not, so a regrade names
        the same line."""
        header = self.loop_header(err.file, err.line) if err.file else None
        if header is None:
            return
        err.line, err.text = header, self.line(err.file, header)
        err.message += " inside the loop that starts here"
        if err.traceback:
            err.traceback[-1] = {**err.traceback[-1], "line": header, "text": err.text or ""}

    def fault_location(self, dump: Path) -> tuple[str, int] | None:
        """The innermost submission frame of a faulthandler dump, as (relative file, line)."""
        try:
            if dump.stat().st_size > 1_000_000:
                return None
            text = dump.read_text("utf-8", errors="replace")
        except OSError:
            return None
        for row in text.splitlines():
            m = _FAULT_LINE.match(row)
            if m:
                rel = self.rel(m.group(1))
                if rel:
                    return rel, int(m.group(2))
        return None
