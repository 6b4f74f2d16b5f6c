"""Batch inputs: Canvas bulk-download names, a folder or zip of submissions, the roster CSV."""

from __future__ import annotations

import csv
import re
import shutil
import stat
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from grader.batch import BatchError

# Canvas: <lastfirst>[_late]_<userid>_<submissionid>_<original name>. lastfirst is the sortable
# name lower-cased with everything but letters and digits removed.
CANVAS_NAME = re.compile(
    r"^(?P<lastfirst>[a-z0-9]+?)(?P<late>_late)?_(?P<user>\d+)_(?P<sub>\d+)_(?P<orig>.+)$",
    re.IGNORECASE,
)
# Canvas appends -1, -2, ... to a resubmitted file's name; a module name cannot hold it.
RESUBMIT_SUFFIX = re.compile(r"^(?P<stem>.+?)-\d+(?P<ext>\.py)$", re.IGNORECASE)
SUBMISSION_SUFFIXES = (".py", ".zip")
MAX_ENTRY_BYTES = 200 * 1024 * 1024
MAX_TOTAL_BYTES = 4 * 1024 * 1024 * 1024


@dataclass(frozen=True)
class CanvasName:
    """The parts of a Canvas bulk-download file name."""

    lastfirst: str
    user_id: str
    submission_id: str
    original: str
    late: bool


@dataclass
class Student:
    """Who a submission belongs to (from the Canvas name and the roster)."""

    name: str
    user_id: str = ""
    sis_user_id: str = ""
    sis_login_id: str = ""
    section: str = ""


@dataclass
class Submission:
    """One student's submission as the batch grades it."""

    key: str  # the output folder name: unique, filesystem-safe
    path: Path  # what ``grader run`` is given: a .py file, a folder or a zip
    student: Student
    late: bool = False
    submission_id: str = ""
    files: list[str] = field(default_factory=list)  # original names, for the index


def parse_canvas_name(name: str) -> CanvasName | None:
    """Split a Canvas bulk-download file name.

    Args:
        name: A file name (no folders).

    Returns:
        The parts, or None when the name is not in Canvas's form.
    """
    m = CANVAS_NAME.match(name)
    if not m:
        return None
    return CanvasName(
        lastfirst=m["lastfirst"].lower(),
        user_id=m["user"],
        submission_id=m["sub"],
        original=m["orig"],
        late=bool(m["late"]),
    )


def original_name(name: str) -> str:
    """The file name a student gave, without Canvas's resubmission counter on ``.py`` files."""
    m = RESUBMIT_SUFFIX.match(name)
    return f"{m['stem']}{m['ext']}" if m else name


def safe_key(text: str) -> str:
    """A folder name from arbitrary text: lower-case letters, digits, ``_`` and ``-``."""
    key = re.sub(r"[^a-z0-9_-]+", "_", text.lower()).strip("_-")
    return (key or "submission")[:80]


# -- roster ---------------------------------------------------------------------------------

_ROSTER_COLUMNS = {
    "user_id": ("id", "userid", "canvasid", "canvasuserid", "user"),
    "name": ("student", "name", "studentname", "sortablename", "fullname"),
    "sis_user_id": ("sisuserid", "sisid", "studentid"),
    "sis_login_id": ("sisloginid", "loginid", "login", "username"),
    "section": ("section", "sections"),
}


def load_roster(path: Path) -> dict[str, Student]:
    """Read a roster CSV (a Canvas gradebook export or any CSV with similar columns).

    Args:
        path: The CSV file.

    Returns:
        Students by Canvas user id (and by SIS login id, for submissions named without ids).

    Raises:
        BatchError: The file is missing, or it has no id or name column.
    """
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"roster {path}: cannot read: {exc}") from exc
    reader = csv.DictReader(text.splitlines())
    headers = {re.sub(r"[^a-z0-9]", "", (h or "").lower()): h for h in reader.fieldnames or []}
    cols = {}
    for key, names in _ROSTER_COLUMNS.items():
        cols[key] = next((headers[n] for n in names if n in headers), None)
    if cols["user_id"] is None and cols["sis_login_id"] is None:
        raise BatchError(f"roster {path}: needs an 'ID' or 'SIS Login ID' column")
    out: dict[str, Student] = {}
    for row in reader:
        def get(key: str, row: dict = row) -> str:
            col = cols[key]
            return (row.get(col) or "").strip() if col else ""

        if get("name").lower().startswith("points possible"):
            continue
        s = Student(get("name"), get("user_id"), get("sis_user_id"), get("sis_login_id"),
                    get("section"))
        if s.user_id:
            out[s.user_id] = s
        if s.sis_login_id:
            out.setdefault(s.sis_login_id.lower(), s)
    return out


# -- collecting submissions -----------------------------------------------------------------


def _copy_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, dest: Path) -> None:
    if stat.S_ISLNK(info.external_attr >> 16):
        raise BatchError(f"{info.filename}: symbolic links are not extracted")
    if info.file_size > MAX_ENTRY_BYTES:
        raise BatchError(f"{info.filename}: {info.file_size} bytes is more than a submission may be")
    dest.parent.mkdir(parents=True, exist_ok=True)
    with zf.open(info) as src, dest.open("wb") as out:
        shutil.copyfileobj(src, out, 1 << 20)


def _entry_name(raw: str) -> str | None:
    from grader.intake.unpack import safe_name

    try:
        name = safe_name(raw)
    except Exception as exc:  # an unsafe name in a download is refused, never written
        raise BatchError(str(exc)) from exc
    if name is None or name.startswith("__MACOSX/"):
        return None
    return None if name.rsplit("/", 1)[-1].startswith(".") else name


def _group(items: list[tuple[str, object]], roster: dict[str, Student]) -> list[dict]:
    """Group (file name, source) pairs by Canvas user id; other names stand alone."""
    groups: dict[str, dict] = {}
    for name, src in sorted(items, key=lambda t: t[0]):
        cn = parse_canvas_name(name)
        if cn is not None:
            gid = f"canvas:{cn.user_id}"
            g = groups.setdefault(gid, {"canvas": cn, "members": [], "late": False})
            g["late"] = g["late"] or cn.late
            g["members"].append((original_name(cn.original), src))
        elif "/" in name:  # a zip entry inside a folder: the top folder is the submission
            top, rest = name.split("/", 1)
            g = groups.setdefault(f"plain:{top}", {"canvas": None, "stem": top, "members": [],
                                                   "late": False, "folder": True})
            g["members"].append((rest, src))
        else:
            stem = Path(name).stem if not isinstance(src, Path) or src.is_file() else name
            groups[f"plain:{name}"] = {"canvas": None, "stem": stem, "members": [(name, src)],
                                       "late": False}
    out = []
    for g in groups.values():
        cn = g["canvas"]
        if cn is not None:
            s = roster.get(cn.user_id) or Student(cn.lastfirst, cn.user_id)
            if not s.name:
                s.name = cn.lastfirst
            g["student"], g["key"] = s, safe_key(f"{cn.lastfirst}_{cn.user_id}")
        else:
            s = roster.get(g["stem"].lower()) or Student(g["stem"])
            g["student"], g["key"] = s, safe_key(g["stem"])
        out.append(g)
    return out


def _unique(key: str, used: set[str]) -> str:
    k, n = key, 2
    while k in used:
        k, n = f"{key}_{n}", n + 1
    used.add(k)
    return k


def collect_submissions(
    input_path: Path, work_dir: Path, roster: dict[str, Student] | None = None
) -> list[Submission]:
    """Find every submission in INPUT (a folder, or a Canvas bulk-download zip).

    Files named in Canvas's form are grouped by user id: one file is graded as it is, several
    are put in one folder under their original names. Zip entries are extracted into
    ``work_dir`` (checked names, no links, size-capped); folder inputs are used in place.

    Args:
        input_path: The batch INPUT.
        work_dir: Where extracted or regrouped submissions go.
        roster: Students by user id (``load_roster``).

    Returns:
        The submissions, sorted by key.

    Raises:
        BatchError: INPUT is neither a folder nor a zip, or the zip is unreadable.
    """
    roster = roster or {}
    input_path = Path(input_path)
    zf = None
    if input_path.is_dir():
        items = _folder_items(input_path)
    elif input_path.is_file() and zipfile.is_zipfile(input_path):
        try:
            zf = zipfile.ZipFile(input_path)
        except (OSError, zipfile.BadZipFile, NotImplementedError, EOFError, ValueError) as exc:
            raise BatchError(f"{input_path}: cannot read the zip: {exc}") from exc
    else:
        raise BatchError(f"{input_path}: neither a folder nor a zip of submissions")
    used: set[str] = set()
    subs: list[Submission] = []
    try:
        if zf is not None:
            items = _zip_items(zf, input_path)
        for g in _group(items, roster):
            key = _unique(g["key"], used)
            subs.append(_submission(g, key, Path(work_dir) / key, zf))
    finally:
        if zf is not None:
            zf.close()
    return sorted(subs, key=lambda s: s.key)


def _folder_items(folder: Path) -> list[tuple[str, object]]:
    items: list[tuple[str, object]] = []
    for child in sorted(folder.iterdir()):
        if child.name.startswith(".") or child.name == "__MACOSX":
            continue
        # Every file of a Canvas-named download belongs to its student's submission;
        # otherwise only folders, .py files and zips are submissions.
        if (child.is_dir() or child.suffix.lower() in SUBMISSION_SUFFIXES
                or parse_canvas_name(child.name) is not None):
            items.append((child.name, child))
    return items


def _zip_items(zf: zipfile.ZipFile, input_path: Path) -> list[tuple[str, object]]:
    items: list[tuple[str, object]] = []
    total = 0
    for info in zf.infolist():
        if info.is_dir():
            continue
        name = _entry_name(info.filename)
        if name is None:
            continue
        # Canvas's download is flat; a Canvas-named file is its student's wherever it is.
        base = name.rsplit("/", 1)[-1]
        if parse_canvas_name(base) is None:
            base = name
        total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise BatchError(f"{input_path}: more than {MAX_TOTAL_BYTES} bytes uncompressed")
        items.append((base, info))
    return items


def _submission(g: dict, key: str, dest: Path, zf: zipfile.ZipFile | None) -> Submission:
    """One student's group of files as a submission: a lone file or folder of a plain input
    is graded in place; anything else is put together under ``dest``."""
    members = g["members"]
    cn = g["canvas"]
    if len(members) == 1 and isinstance(members[0][1], Path) and cn is None:
        path = members[0][1]
    else:
        if dest.exists():
            shutil.rmtree(dest)
        for orig, src in members:
            target = dest / orig
            if isinstance(src, Path):
                if src.is_dir():
                    shutil.copytree(src, target, symlinks=False)
                else:
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(src, target)
            else:
                _copy_member(zf, src, target)
        single = len(members) == 1 and not g.get("folder")
        path = dest / members[0][0] if single else dest
    return Submission(key=key, path=path, student=g["student"], late=g["late"],
                      submission_id=cn.submission_id if cn else "",
                      files=[m[0] for m in members])
