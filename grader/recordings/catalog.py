"""Find the recordings of a folder and their truth sidecars."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from grader.recordings import RecordingError
from grader.recordings.truth import truth_path_for


@dataclass
class Recording:
    """One recording: ``NAME.mcap``, ``NAME.bag`` or a rosbag2 folder ``NAME/``."""

    name: str
    path: Path
    truth_path: Path | None


def _is_rosbag2_folder(path: Path) -> bool:
    return path.is_dir() and (
        (path / "metadata.yaml").is_file() or any(path.glob("*.mcap")) or any(path.glob("*.db3"))
    )


def find_recordings(folder: Path | str) -> list[Recording]:
    """List the recordings directly inside a folder, sorted by name.

    A recording is a file ``NAME.mcap`` or ``NAME.bag``, or a rosbag2 folder ``NAME/`` (with
    ``metadata.yaml``, or at least an ``.mcap`` or ``.db3`` in it). Its truth is
    ``NAME.truth.json`` beside it; ``truth_path`` is None when there is none. Hidden entries
    and half-written ones (``*.part``) are skipped.

    Args:
        folder: The folder to look in.

    Returns:
        The recordings.

    Raises:
        RecordingError: The folder does not exist, or two recordings share a name.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"{folder}: no such folder of recordings")
    found: dict[str, Recording] = {}
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith(".") or ".part" in entry.name:
            continue
        if entry.is_file() and entry.suffix in (".mcap", ".bag"):
            name = entry.name[: -len(entry.suffix)]
        elif _is_rosbag2_folder(entry):
            name = entry.name
        else:
            continue
        if name in found:
            raise RecordingError(
                f"{folder}: two recordings are named {name!r}: {found[name].path.name} and "
                f"{entry.name}"
            )
        truth = truth_path_for(entry)
        found[name] = Recording(name, entry, truth if truth.is_file() else None)
    return [found[k] for k in sorted(found)]
