"""Write a corpus item as a submission folder: its base node with the student's change appended."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

CORPUS = Path(__file__).resolve().parent
REPO = CORPUS.parents[1]
BASES = {
    "skeleton": REPO / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py",
    "reference": REPO / "reference" / "cylinder_node.py",
}
MARK_LINE = b"# CORPUS-LINE"
NODE_FILE = "cylinder_node.py"


@dataclass
class Built:
    """A submission written from a corpus item.

    Attributes:
        path: The submission (a folder, or a zip for packaging items).
        node_file: The file the grader should grade, relative to the submission.
        lines: 1-based lines marked ``# CORPUS-LINE`` in the node file.
        texts: Those lines' text, stripped of the marker.
    """

    path: Path
    node_file: str = NODE_FILE
    lines: list[int] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)


def item_path(kind: str, name: str) -> Path:
    """The corpus file or folder of an item.

    Args:
        kind: ``broken``, ``hostile`` or ``packaging``.
        name: The item's name.

    Returns:
        ``tests/corpus/KIND/NAME.py`` or the folder ``tests/corpus/KIND/NAME``.
    """
    folder = CORPUS / kind / name
    return folder if folder.is_dir() else CORPUS / kind / f"{name}.py"


def compose(snippet: bytes, subs: dict[str, str] | None = None) -> bytes:
    """Append a snippet to the base its first line names; fill in the placeholders.

    Args:
        snippet: The item's bytes (not necessarily UTF-8: the non-UTF-8 item is latin-1).
        subs: Placeholder -> value (``@BAGS@`` and friends).

    Returns:
        The whole node file's bytes.
    """
    first = snippet.split(b"\n", 1)[0].decode("ascii", "replace")
    base = first.split(":", 1)[1].strip() if first.startswith("# base:") else "none"
    for key, value in (subs or {}).items():
        snippet = snippet.replace(key.encode(), value.encode())
    if base == "none":
        return snippet
    head = BASES[base].read_bytes().rstrip(b"\n")
    return head + b"\n\n\n# ---- the student's change (corpus) ----\n" + snippet


def marked(data: bytes) -> tuple[list[int], list[str]]:
    """The lines carrying ``# CORPUS-LINE`` (1-based) and their text without the marker."""
    lines, texts = [], []
    for i, line in enumerate(data.split(b"\n"), 1):
        if MARK_LINE in line:
            lines.append(i)
            texts.append(line.split(MARK_LINE)[0].decode("utf-8", "replace").strip())
    return lines, texts


def build(kind: str, name: str, dest: Path, subs: dict[str, str] | None = None) -> Built:
    """Write item KIND/NAME as a submission folder under DEST.

    Args:
        kind: ``broken`` or ``hostile``.
        name: The item.
        dest: A fresh folder; the submission is ``dest/NAME``.
        subs: Placeholder values.

    Returns:
        What was written.
    """
    src = item_path(kind, name)
    out = dest / name
    out.mkdir(parents=True)
    if src.is_dir():
        # A folder item: every file copied, placeholders filled; node.py (if any) is composed.
        for p in sorted(src.rglob("*")):
            if p.is_dir() or "__pycache__" in p.parts:
                continue
            rel = p.relative_to(src)
            target = out / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            data = p.read_bytes()
            target.write_bytes(compose(data, subs) if rel.suffix == ".py" else data)
        node = NODE_FILE
    else:
        (out / NODE_FILE).write_bytes(compose(src.read_bytes(), subs))
        node = NODE_FILE
    lines, texts = marked((out / node).read_bytes()) if (out / node).exists() else ([], [])
    return Built(out, node, lines, texts)


def copy_base(base: str, dest: Path, name: str = NODE_FILE) -> Path:
    """Copy a base node file to DEST/NAME (for packaging items)."""
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(BASES[base], dest / name)
    return dest / name
