"""Which files of a submission are kept, which are skipped and why, and top-folder unwrapping."""

from __future__ import annotations

from collections.abc import Iterable

# Folders that are never the student's source, at any depth.
SKIP_DIRS: dict[str, str] = {
    ".git": "git metadata",
    "__pycache__": "compiled Python cache",
    ".venv": "virtual environment",
    ".pytest_cache": "tool cache",
    ".mypy_cache": "tool cache",
    ".ruff_cache": "tool cache",
    ".tox": "tool cache",
    ".ipynb_checkpoints": "notebook checkpoints",
    "node_modules": "JavaScript dependencies",
    "__MACOSX": "macOS zip metadata",
}
# colcon writes these next to src/ (or at the root when built inside a package).
COLCON_DIRS = ("build", "install", "log")
COLCON_WHY = "colcon build output"

JUNK_FILES = {".DS_Store", "Thumbs.db", "desktop.ini"}
BAG_SUFFIXES = (".mcap", ".db3", ".bag", ".db3-shm", ".db3-wal", ".mcap.zstd", ".db3.zstd")
BAG_WHY = "ROS bag file (the grader supplies the recordings)"
# Data files that are skipped above IntakeLimits.data_file_bytes (small ones may be config).
DATA_SUFFIXES = (
    ".pcd", ".ply", ".las", ".npy", ".npz", ".h5", ".hdf5", ".pkl", ".pickle", ".pt", ".pth",
    ".mp4", ".avi", ".mov", ".mkv", ".bin", ".raw", ".csv", ".png", ".jpg", ".jpeg",
)
ARCHIVE_SUFFIXES = (".zip", ".tar", ".tar.gz", ".tgz", ".tar.xz", ".tar.bz2", ".7z", ".rar", ".gz")
COMPILED_SUFFIXES = (".pyc", ".pyo")


def is_junk(path: str) -> bool:
    """Return True for OS litter (macOS resource forks, Finder/Explorer files).

    Args:
        path: Relative posix path.

    Returns:
        Whether the entry is litter that must not influence top-folder unwrapping.
    """
    parts = path.split("/")
    name = parts[-1]
    return "__MACOSX" in parts or name in JUNK_FILES or name.startswith("._")


def unwrap_prefix(paths: Iterable[str], max_levels: int = 4) -> list[str]:
    """Return the chain of single top folders to strip (``repo-main/`` of a GitHub zip).

    Stops at ``src`` (a colcon workspace keeps its layout) and at a Python package folder
    (its name is part of the import path).

    Args:
        paths: Relative posix file paths (junk already removed).
        max_levels: Most folders to strip.

    Returns:
        The folder names to strip, outermost first (empty when nothing is wrapped).
    """
    current = [p.split("/") for p in paths]
    chain: list[str] = []
    while current and len(chain) < max_levels:
        if any(len(parts) == 1 for parts in current):
            break  # a file at this level: not a wrapper
        tops = {parts[0] for parts in current}
        if len(tops) != 1:
            break
        top = tops.pop()
        if top == "src" or any(parts[1:] == ["__init__.py"] for parts in current):
            break
        if top in SKIP_DIRS or top in COLCON_DIRS:
            break
        chain.append(top)
        current = [parts[1:] for parts in current]
    return chain


class SkipRules:
    """Decide, per relative path, whether a file is kept; directories are reported once."""

    def __init__(self, paths: Iterable[str], per_file_bytes: int, data_file_bytes: int) -> None:
        """Prepare the rules for one submission.

        Args:
            paths: Every relative file path of the submission (after unwrapping).
            per_file_bytes: Files larger than this are skipped.
            data_file_bytes: Data files (point clouds, arrays, media) larger than this are skipped.
        """
        self.per_file_bytes = per_file_bytes
        self.data_file_bytes = data_file_bytes
        all_paths = list(paths)
        # Prefixes (tuples of parts) that have a src/ folder: their build/install/log are colcon's.
        self._has_src: set[tuple[str, ...]] = set()
        self._venvs: set[tuple[str, ...]] = set()
        self._colcon_ignore: set[tuple[str, ...]] = set()
        for p in all_paths:
            parts = tuple(p.split("/"))
            for i, part in enumerate(parts[:-1]):
                if part == "src":
                    self._has_src.add(parts[:i])
            if parts[-1] == "pyvenv.cfg":
                self._venvs.add(parts[:-1])
            if parts[-1] == "COLCON_IGNORE":
                self._colcon_ignore.add(parts[:-1])

    def skipped_dir(self, path: str) -> tuple[str, str] | None:
        """Return (folder path with trailing slash, why) when a folder of PATH is skipped.

        Args:
            path: Relative posix file path.

        Returns:
            The outermost skipped folder and the reason, or None.
        """
        parts = tuple(path.split("/"))
        for i, part in enumerate(parts[:-1]):
            prefix = parts[: i + 1]
            folder = "/".join(prefix) + "/"
            if part in SKIP_DIRS:
                return folder, SKIP_DIRS[part]
            if prefix in self._venvs:
                return folder, "virtual environment"
            if part in COLCON_DIRS and (
                i == 0 or parts[:i] in self._has_src or prefix in self._colcon_ignore
            ):
                return folder, COLCON_WHY
        return None

    def file_reason(self, path: str, size: int) -> str | None:
        """Return why a single file is skipped (folders aside), or None to keep it.

        Args:
            path: Relative posix file path.
            size: Its size in bytes as declared (zip header, lstat, git tree).

        Returns:
            A plain reason, or None.
        """
        name = path.rsplit("/", 1)[-1]
        lower = name.lower()
        if is_junk(path):
            return "operating-system litter"
        if lower.endswith(BAG_SUFFIXES):
            return BAG_WHY
        if lower.endswith(COMPILED_SUFFIXES):
            return "compiled Python"
        if name == ".git":
            return "git metadata"
        if size > self.per_file_bytes:
            return f"larger than {_mb(self.per_file_bytes)} ({_mb(size)})"
        if lower.endswith(DATA_SUFFIXES) and size > self.data_file_bytes:
            return f"data file larger than {_mb(self.data_file_bytes)} ({_mb(size)})"
        return None


def is_archive(path: str) -> bool:
    """Return True when PATH names an archive (kept out unless it is the whole submission).

    Args:
        path: Relative posix path.

    Returns:
        Whether the file name has an archive suffix.
    """
    return path.lower().endswith(ARCHIVE_SUFFIXES)


def _mb(n: int) -> str:
    """Format a byte count for a reason string."""
    if n >= 1024 * 1024:
        return f"{n / (1024 * 1024):.1f} MB".replace(".0 MB", " MB")
    if n >= 1024:
        return f"{n / 1024:.0f} kB"
    return f"{n} bytes"
