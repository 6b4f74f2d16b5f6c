"""``grader fixtures make``: write the synthetic recordings and their truth sidecars."""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grader.recordings import RecordingError, room, scenes
from grader.recordings.scenes import SPECS, build_scene, poses, render
from grader.recordings.truth import Truth, TruthFrame, save_truth
from grader.recordings.writer import write_rosbag2
from grader.resources import cache_dir, recordings_dir

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable, Iterator

    from grader.recordings.model import CloudMessage

DEFAULT_SEED = 1
DECIMATION = 4  # bundled copies: 1280x720 -> 320x180, every 4th pixel of the full render
# Cached full-resolution copies are remade when the scene code changes (any edit of
# scenes.py or room.py) or numpy's major version does (its random streams may change with it).
_SCENE_CODE = b"".join(Path(m.__file__).read_bytes() for m in (scenes, room))
GENERATOR_VERSION = (
    "scenes-"
    + hashlib.sha256(_SCENE_CODE).hexdigest()[:12]
    + f"-numpy{np.__version__.split('.')[0]}"
)


def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def write_recording(
    folder: Path, name: str, seed: int, full: bool, frames: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Path:
    """Render and write one recording as ``folder/NAME/`` plus ``folder/NAME.truth.json``.

    Frames are rendered at full resolution one at a time (so truth counts full-resolution
    points) and decimated by :data:`DECIMATION` unless ``full``.

    Args:
        folder: Where to write (created if missing).
        name: One of :data:`grader.recordings.scenes.SPECS`.
        seed: The seed.
        full: 1280x720 and the full frame count instead of the bundled copy.
        frames: Write only the first ``frames`` frames (default: the recording's count).
        progress: Called as ``progress(task, done, total)`` after each frame is rendered.

    Returns:
        The recording folder.

    Raises:
        RecordingError: Unknown name.
    """
    if name not in SPECS:
        raise RecordingError(f"unknown synthetic recording {name!r}; one of {', '.join(SPECS)}")
    spec = SPECS[name]
    n = spec.frames_full if full else spec.frames_bundled
    n = n if frames is None else min(n, frames)
    k = 1 if full else DECIMATION
    folder.mkdir(parents=True, exist_ok=True)
    scene = build_scene(name, seed)
    truth_frames: list[TruthFrame] = []
    shape: list[tuple[int, int]] = []

    def messages() -> Iterator[CloudMessage]:
        for i, pose in enumerate(poses(name, n, seed)):
            frame = render(scene, pose, i, seed).decimated(k)
            truth_frames.append(frame.truth)
            shape.append((frame.width, frame.height))
            if progress is not None:
                progress(f"render {name}", i + 1, n)
            yield frame.message(index=i)

    t0 = time.perf_counter()
    path = write_rosbag2(folder / name, messages())
    save_truth(Truth(frames=truth_frames), folder / f"{name}.truth.json")
    w, h = shape[0]
    _progress(
        f"{name}: {n} frames {w}x{h}, {_size(path) / 1e6:.1f} MB, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return path


def make_fixtures(
    out: Path | None, full: bool, seed: int | None, only: list[str] | None
) -> list[Path]:
    """Generate the synthetic recordings.

    Args:
        out: Output folder; default the bundled ``fixtures/recordings`` or, with ``full``,
            ``cache_dir()/full``.
        full: Full resolution (1280x720) and frame counts.
        seed: The seed (None: :data:`DEFAULT_SEED`).
        only: Names to make (None: all).

    Returns:
        The recording folders written.

    Raises:
        RecordingError: An unknown name in ``only``.
    """
    seed = DEFAULT_SEED if seed is None else int(seed)
    names = list(SPECS) if not only else list(only)
    unknown = [n for n in names if n not in SPECS]
    if unknown:
        raise RecordingError(
            f"unknown synthetic recording(s) {', '.join(unknown)}; one of {', '.join(SPECS)}"
        )
    if out is None:
        out = _full_dir(seed) if full else recordings_dir()
    out = Path(out)
    if full:
        # Through the same atomic install as ensure_full, which may be reading this folder.
        return [_install(out, name, seed, force=True) for name in names]
    return [write_recording(out, name, seed, full) for name in names]


def _full_dir(seed: int) -> Path:
    base = cache_dir() / "full"
    return base if seed == DEFAULT_SEED else base / f"seed-{seed}"


def _marker(folder: Path, name: str) -> Path:
    return folder / f"{name}.generator"


def _stamp(seed: int) -> str:
    return f"{GENERATOR_VERSION} seed={seed}\n"


def _current(folder: Path, name: str, seed: int) -> bool:
    try:
        stamp = _marker(folder, name).read_text(encoding="utf-8")
    except OSError:
        return False
    return (
        stamp == _stamp(seed)
        and (folder / name / "metadata.yaml").is_file()
        and (folder / f"{name}.truth.json").is_file()
    )


def _install(dest: Path, name: str, seed: int, *, force: bool = False,
             progress: Callable[[str, int, int], None] | None = None) -> Path:
    """Render a full-resolution recording privately, then rename it into ``dest``.

    Renaming a finished folder is atomic, so a reader never sees half a recording. When
    several processes race, the first rename wins and the others keep the winner's copy
    (the output is deterministic, so it is the same recording). A copy is replaced only if
    ``force`` or its marker says another generator or seed made it.
    """
    dest.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=dest))
    target = dest / name
    try:
        write_recording(tmp, name, seed, full=True, progress=progress)
        if not force and _current(dest, name, seed):
            return target  # another process finished first
        try:
            marker = _marker(dest, name).read_text(encoding="utf-8")
        except OSError:
            marker = None  # none yet: a racing process is installing, or nothing is there
        if target.exists() and (force or (marker is not None and marker != _stamp(seed))):
            trash = Path(tempfile.mkdtemp(prefix=f".{name}-old-", dir=dest))
            try:
                os.rename(target, trash / name)
            except OSError:
                pass  # another process moved it first
        try:
            os.rename(tmp / name, target)
        except OSError:
            pass  # another process's copy landed first
        os.replace(tmp / f"{name}.truth.json", dest / f"{name}.truth.json")
        (tmp / "stamp").write_text(_stamp(seed), encoding="utf-8")
        os.replace(tmp / "stamp", _marker(dest, name))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        for old in dest.glob(f".{name}-old-*"):
            shutil.rmtree(old, ignore_errors=True)
    return target


def ensure_full(name: str, seed: int = DEFAULT_SEED,
                progress: Callable[[str, int, int], None] | None = None) -> Path:
    """Return the full-resolution recording ``name`` in the cache, generating it if missing.

    It lives in ``cache_dir()/full`` (``full/seed-N`` for another seed) with
    ``NAME.truth.json`` and a ``NAME.generator`` marker beside it; a copy made by another
    version of the scene code is regenerated. Safe when several processes call it at once.

    Args:
        name: One of :data:`grader.recordings.scenes.SPECS`.
        seed: The seed.
        progress: Called as ``progress(task, done, total)`` per frame while rendering.

    Returns:
        The rosbag2 folder.

    Raises:
        RecordingError: Unknown name.
    """
    if name not in SPECS:
        raise RecordingError(f"unknown synthetic recording {name!r}; one of {', '.join(SPECS)}")
    dest = _full_dir(seed)
    if _current(dest, name, seed):
        return dest / name
    return _install(dest, name, seed, progress=progress)


def is_full_current(name: str, seed: int = DEFAULT_SEED) -> bool:
    """Whether the full-resolution copy of ``name`` is in the cache already (no render needed).

    Args:
        name: A recording name.
        seed: The seed.

    Returns:
        True when :func:`ensure_full` would return without rendering.
    """
    return name in SPECS and _current(_full_dir(seed), name, seed)


def cli_make(args: argparse.Namespace) -> int:
    """Run ``grader fixtures make [--full] [--out DIR] [--seed N] [--only NAME...]``.

    Args:
        args: ``full``, ``out``, ``seed``, ``only`` from the command line.

    Returns:
        0 on success, 2 for an unknown recording name.
    """
    out = Path(args.out) if getattr(args, "out", None) else None
    try:
        paths = make_fixtures(out, bool(args.full), args.seed, args.only or None)
    except RecordingError as exc:
        print(f"grader fixtures make: {exc}", file=sys.stderr)
        return 2
    if paths:
        folder = paths[0].parent
        total = sum(_size(p) + _size(folder / f"{p.name}.truth.json") for p in paths)
        _progress(f"{len(paths)} recording(s), {total / 1e6:.1f} MB in {folder}")
    return 0
