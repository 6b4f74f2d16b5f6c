"""``DIR/similarity.html``: the most similar pairs of submissions (copydetect winnowing)."""

from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass
from html import escape
from pathlib import Path

from grader.batch.canvas import Submission

NOISE_T = 25  # copydetect's defaults: k-grams of 25 tokens, any 30-token match guaranteed
GUARANTEE_T = 30
TOP_PAIRS = 30
MAX_SOURCE = 300_000
LOOK_AT = 0.5  # pairs above this fraction are highlighted (a place to look, not a verdict)
SKIP_PARTS = {"__pycache__", "__MACOSX", ".git", "build", "install", "log"}


@dataclass
class Pair:
    """Two submissions and how much of each matched the other."""

    a: str
    b: str
    sim_a: float
    sim_b: float
    tokens: int
    page: str

    @property
    def top(self) -> float:
        return max(self.sim_a, self.sim_b)


def submission_source(path: Path) -> str:
    """Every ``.py`` file of a submission (file, folder or zip) joined with file headers."""
    path = Path(path)
    parts: list[tuple[str, str]] = []
    if path.is_file() and path.suffix.lower() == ".py":
        parts.append((path.name, path.read_text("utf-8", errors="replace")))
    elif path.is_dir():
        for p in sorted(path.rglob("*.py")):
            rel = p.relative_to(path)
            if SKIP_PARTS & set(rel.parts) or p.is_symlink():
                continue
            parts.append((rel.as_posix(), p.read_text("utf-8", errors="replace")))
    elif path.is_file() and zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            for info in sorted(zf.infolist(), key=lambda i: i.filename):
                name = info.filename.replace("\\", "/")
                if (info.is_dir() or not name.endswith(".py") or info.file_size > MAX_SOURCE
                        or SKIP_PARTS & set(name.split("/"))):
                    continue
                parts.append((name, zf.read(info).decode("utf-8", errors="replace")))
    text = "".join(f"# ==== {name} ====\n{body}\n" for name, body in parts)
    return text[:MAX_SOURCE]


def find_skeleton() -> Path | None:
    """The skeleton the students started from (excluded as base code), when bundled."""
    from grader.resources import data_root

    for p in (data_root() / "fixtures" / "submissions" / "skeleton",
              data_root() / "skeleton"):
        if p.is_dir() and any(p.glob("*.py")):
            return p
    return None


def _stable_hash(text: str) -> int:
    return int.from_bytes(hashlib.blake2b(text.encode("utf-8", "surrogatepass"),
                                          digest_size=8).digest(), "little", signed=True)


def _stable_kgram_hashes() -> None:
    """Have copydetect hash its k-grams the same in every process.

    It hashes them with the built-in ``hash``, salted per process, so which k-grams the
    winnowing keeps, and the tokens two submissions are found to share, moved from run to run
    (9000 or 9005 for the same pair): a regrade's page changed, and shards merged could not
    give the page one batch gives.
    """
    from copydetect import utils

    utils.hash = _stable_hash  # the name hashed_kgrams looks up, before the built-in


def similar_pairs(
    sources: dict[str, str], skeleton: Path | None
) -> tuple[list[Pair], dict[str, object]]:
    """Compare every pair of submissions, skeleton code excluded.

    Args:
        sources: Source text by submission key.
        skeleton: The skeleton folder, or None.

    Returns:
        Pairs sorted most similar first, and the fingerprints by key (for the pages).
    """
    import numpy as np
    from copydetect import CodeFingerprint, compare_files

    _stable_kgram_hashes()
    boiler = np.array([], dtype=np.int64)
    if skeleton is not None:
        hashes = []
        for p in sorted(skeleton.glob("*.py")):
            fp = CodeFingerprint(str(p), NOISE_T, 1)
            hashes.extend(fp.hashes)
        boiler = np.unique(np.array(hashes, dtype=np.int64))
    fps = {}
    for key, text in sources.items():
        if text.strip():
            fps[key] = CodeFingerprint(f"{key}.py", NOISE_T, GUARANTEE_T - NOISE_T + 1,
                                       boilerplate=boiler, fp=io.StringIO(text))
    keys = sorted(fps)
    pairs = []
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            tokens, (sa, sb), _ = compare_files(fps[a], fps[b])
            if tokens:
                pairs.append(Pair(a, b, float(sa), float(sb), int(tokens), f"{a}__{b}.html"))
    pairs.sort(key=lambda p: (-p.top, p.a, p.b))
    return pairs, fps


_STYLE = """<style>
body { font-family: system-ui, sans-serif; margin: 2rem; color: #222; }
.warn { background: #eef4ff; border-left: 4px solid #4a7bd0; padding: .5rem 1rem; }
table { border-collapse: collapse; } th, td { padding: .25rem .6rem; border-bottom: 1px solid #ddd; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.look td { background: #fff4e0; }
.cols { display: flex; gap: 1rem; } .cols > div { flex: 1; min-width: 0; }
pre { background: #f7f7f7; padding: .5rem; overflow-x: auto; font-size: 12px; }
mark { background: #ffd54f; }
</style>"""
_LABEL = (
    "A place to look, never a verdict. These scores count shared token sequences after the "
    "skeleton's code is removed. Similar code also comes from course examples, common "
    "libraries, the same tutorial or simply the same correct approach. Read the code and talk "
    "to the students before drawing any conclusion."
)


def _pair_page(pair: Pair, fps: dict) -> str:
    from copydetect import compare_files
    from copydetect.utils import highlight_overlap

    _, _, (sl_a, sl_b) = compare_files(fps[pair.a], fps[pair.b])
    cols = []
    for key, sl, sim in ((pair.a, sl_a, pair.sim_a), (pair.b, sl_b, pair.sim_b)):
        raw = fps[key].raw_code
        if getattr(sl, "shape", (0,))[0] and sl.size:
            html, _ = highlight_overlap(raw, sl, "<mark>", "</mark>", escape_html=True)
        else:
            html = escape(raw)
        cols.append(f"<div><h2>{escape(key)} — {sim:.0%} matched</h2><pre>{html}</pre></div>")
    return (f"<!doctype html><meta charset=utf-8><title>{escape(pair.a)} / {escape(pair.b)}"
            f"</title>{_STYLE}<p><a href='../similarity.html'>back</a></p>"
            f"<p class=warn>{_LABEL}</p><div class=cols>{''.join(cols)}</div>")


def write_similarity(out_dir: Path, subs: list[Submission],
                     sources: dict[str, str] | None = None) -> Path:
    """Write ``similarity.html`` and a side-by-side page per listed pair.

    Args:
        out_dir: The batch output folder.
        subs: The submissions.
        sources: Their source text by key, when read already (a merge of shards keeps it,
            not the submissions); default: read from each submission.

    Returns:
        The page's path.
    """
    out_dir = Path(out_dir)
    if sources is None:
        sources = {s.key: submission_source(s.path) for s in subs}
    else:
        sources = {s.key: sources.get(s.key, "") for s in subs}
    skeleton = find_skeleton()
    pairs, fps = similar_pairs(sources, skeleton)
    shown = pairs[:TOP_PAIRS]
    pages = out_dir / "similarity"
    pages.mkdir(parents=True, exist_ok=True)
    rows = []
    for p in shown:
        (pages / p.page).write_text(_pair_page(p, fps), encoding="utf-8")
        cls = " class=look" if p.top >= LOOK_AT else ""
        rows.append(f"<tr{cls}><td>{escape(p.a)}</td><td>{escape(p.b)}</td>"
                    f"<td class=num>{p.sim_a:.0%}</td><td class=num>{p.sim_b:.0%}</td>"
                    f"<td class=num>{p.tokens}</td>"
                    f"<td><a href='similarity/{escape(p.page)}'>side by side</a></td></tr>")
    base = (f"Skeleton excluded as base code: {escape(skeleton.name)}/" if skeleton
            else "No skeleton found: its code is not excluded, so expect high scores.")
    body = ("<table><tr><th>submission A</th><th>submission B</th><th>of A matched</th>"
            "<th>of B matched</th><th>tokens</th><th></th></tr>" + "".join(rows) + "</table>"
            if rows else "<p>No two submissions share code beyond the skeleton.</p>")
    html = (f"<!doctype html><meta charset=utf-8><title>Similarity: a place to look</title>"
            f"{_STYLE}<h1>Similar submissions: a place to look</h1><p class=warn>{_LABEL}</p>"
            f"<p>{len(sources)} submissions, {len(pairs)} pairs sharing code; the "
            f"{len(shown)} most similar are listed. {base}</p>{body}")
    path = out_dir / "similarity.html"
    path.write_text(html, encoding="utf-8")
    return path
