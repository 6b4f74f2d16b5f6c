"""The ``cylinder-truth/1`` sidecar format: planes and cylinders per frame."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from grader.recordings import RecordingError
from grader.recordings.model import DEFAULT_TOPIC, OAKD_FRAME

FORMAT = "cylinder-truth/1"
PLANE_KINDS = ("floor", "ceiling", "table", "wall")
COLORS = ("red", "green", "blue", "pink")
SOURCES = ("synthetic", "reference", "manual")


@dataclass
class Plane:
    """A plane a·x + b·y + c·z + d = 0 with a unit normal, in the camera frame."""

    kind: str
    coeffs: list[float]


@dataclass
class Cylinder:
    """A vertical cylinder; ``center`` is the point on the axis at mid-height."""

    color: str
    center: list[float]
    axis: list[float]
    radius: float
    height: float
    visible_points: int


@dataclass
class TruthFrame:
    """Truth for one message, keyed by its ``header.stamp``."""

    stamp_ns: int
    planes: list[Plane] = field(default_factory=list)
    cylinders: list[Cylinder] = field(default_factory=list)


@dataclass
class Truth:
    """A whole sidecar."""

    frames: list[TruthFrame]
    topic: str = DEFAULT_TOPIC
    frame_id: str = OAKD_FRAME
    source: str = "synthetic"

    def by_stamp(self) -> dict[int, TruthFrame]:
        """Map ``stamp_ns`` to its frame."""
        return {f.stamp_ns: f for f in self.frames}

    def to_dict(self) -> dict:
        """Return the JSON document (key order as the format shows it)."""
        return {
            "format": FORMAT,
            "topic": self.topic,
            "frame_id": self.frame_id,
            "source": self.source,
            "frames": [asdict(f) for f in self.frames],
        }


def truth_path_for(recording: Path) -> Path:
    """Return ``NAME.truth.json`` beside a recording ``NAME.mcap``, ``NAME.bag`` or ``NAME/``.

    Args:
        recording: The recording's path.

    Returns:
        The sidecar's path (which may not exist).
    """
    recording = Path(recording)
    name = recording.name
    for suffix in (".mcap", ".bag", ".db3"):
        if name.endswith(suffix) and recording.is_file():
            name = name[: -len(suffix)]
            break
    return recording.parent / f"{name}.truth.json"


def _fail(path: Path | str, why: str) -> RecordingError:
    return RecordingError(f"{path}: not a {FORMAT} file: {why}")


def _floats(value: object, n: int, what: str, path: Path | str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise _fail(path, f"{what} must be a list of {n} numbers")
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError) as exc:
        raise _fail(path, f"{what} must be a list of {n} numbers") from exc


def truth_from_dict(doc: dict, path: Path | str = "<truth>") -> Truth:
    """Validate a parsed sidecar and build a :class:`Truth`.

    Args:
        doc: The parsed JSON document.
        path: Where it came from, for messages.

    Returns:
        The truth.

    Raises:
        RecordingError: The document does not follow the format.
    """
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise _fail(path, f'"format" must be "{FORMAT}"')
    source = doc.get("source", "synthetic")
    if source not in SOURCES:
        raise _fail(path, f'"source" must be one of {", ".join(SOURCES)}')
    frames = []
    for i, fr in enumerate(doc.get("frames") or []):
        where = f"frames[{i}]"
        if not isinstance(fr, dict) or not isinstance(fr.get("stamp_ns"), int):
            raise _fail(path, f"{where}.stamp_ns must be an integer")
        planes = []
        for j, pl in enumerate(fr.get("planes") or []):
            if pl.get("kind") not in PLANE_KINDS:
                raise _fail(path, f"{where}.planes[{j}].kind must be one of {PLANE_KINDS}")
            planes.append(Plane(pl["kind"], _floats(pl.get("coeffs"), 4, "coeffs", path)))
        cylinders = []
        for j, cy in enumerate(fr.get("cylinders") or []):
            if cy.get("color") not in COLORS:
                raise _fail(path, f"{where}.cylinders[{j}].color must be one of {COLORS}")
            cylinders.append(
                Cylinder(
                    color=cy["color"],
                    center=_floats(cy.get("center"), 3, "center", path),
                    axis=_floats(cy.get("axis"), 3, "axis", path),
                    radius=float(cy.get("radius", 0.0)),
                    height=float(cy.get("height", 0.0)),
                    visible_points=int(cy.get("visible_points", 0)),
                )
            )
        frames.append(TruthFrame(fr["stamp_ns"], planes, cylinders))
    return Truth(
        frames=frames,
        topic=str(doc.get("topic", DEFAULT_TOPIC)),
        frame_id=str(doc.get("frame_id", OAKD_FRAME)),
        source=source,
    )


def load_truth(path: Path | str) -> Truth:
    """Read and validate a sidecar.

    Args:
        path: The ``NAME.truth.json`` file.

    Returns:
        The truth.

    Raises:
        RecordingError: The file is missing, not JSON, or not in the format.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise RecordingError(f"{path}: no truth file") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(path, str(exc)) from exc
    return truth_from_dict(doc, path)


def save_truth(truth: Truth, path: Path | str) -> Path:
    """Write a sidecar (stable key order and number formatting, so output is reproducible).

    Args:
        truth: What to write.
        path: Where.

    Returns:
        The path written.
    """
    path = Path(path)
    path.write_text(json.dumps(truth.to_dict(), indent=1) + "\n", encoding="utf-8")
    return path
