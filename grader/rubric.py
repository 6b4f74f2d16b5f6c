"""The rubric: categories, checks and deductions loaded from YAML, and the scoring rules."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from grader.errors import GraderError
from grader.resources import rubrics_dir
from grader.yamlfile import load_yaml


class RubricError(GraderError):
    """A rubric file is missing or malformed."""


@dataclass
class CheckSpec:
    """One check of a category."""

    id: str
    category: str
    name: str
    points: float
    public: bool = True
    # Hidden from the graded results until published, yet run by `grader check` on the public
    # recordings (the pink bonus: the assignment announces it, so the student may see it work).
    self_check: bool = False
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class Category:
    """A rubric category with its checks."""

    id: str
    title: str
    max_score: float
    bonus: bool
    checks: list[CheckSpec]


@dataclass
class Deduction:
    """A deduction the rubric allows (points is None when a TA enters it)."""

    id: str
    name: str
    points: float | None
    once: bool = True


@dataclass
class Rubric:
    """A whole rubric file."""

    id: str
    title: str
    version: int
    path: Path
    recordings: list[str]
    topic: str
    scan_rules: Path
    questions: Path | None
    limits: dict[str, Any]
    seed: int
    timing: dict[str, Any]
    categories: list[Category]
    deductions: list[Deduction]
    engine: str = "standin"  # the ROS engine the node runs on: standin or rclpy (real, Jazzy)
    ros: str = "humble"  # the ROS 2 distro the stand-in models (ROS_DISTRO in the worker)

    def checks(self, public_only: bool = False) -> list[CheckSpec]:
        """Every check in rubric order (optionally only the public ones)."""
        return [c for cat in self.categories for c in cat.checks if c.public or not public_only]

    def category(self, cat_id: str) -> Category:
        for cat in self.categories:
            if cat.id == cat_id:
                return cat
        raise RubricError(f"{self.path}: no category {cat_id!r}")

    def deduction(self, ded_id: str) -> Deduction | None:
        return next((d for d in self.deductions if d.id == ded_id), None)

    @property
    def max_score(self) -> float:
        """Points possible without bonus."""
        return sum(c.max_score for c in self.categories if not c.bonus)

    @property
    def bonus_score(self) -> float:
        return sum(c.max_score for c in self.categories if c.bonus)


def _need(doc: dict, key: str, path: Path, where: str = "") -> Any:
    if key not in doc:
        raise RubricError(f"{path}: {where}missing {key!r}")
    return doc[key]


def load_rubric(path: Path | str | None = None) -> Rubric:
    """Load and validate a rubric.

    Args:
        path: A rubric YAML; None for the bundled ``assignment1``; a bare name for a bundled one.

    Returns:
        The rubric.

    Raises:
        RubricError: The file is missing or does not follow the rubric schema.
    """
    path = _rubric_path(path)
    doc = _read_doc(path)
    base = path.parent
    categories = [_category(cat_id, cat, path)
                  for cat_id, cat in (_need(doc, "categories", path) or {}).items()]
    ids = [c.id for cat in categories for c in cat.checks]
    if len(ids) != len(set(ids)):
        raise RubricError(f"{path}: check ids must be unique")
    deductions = [
        Deduction(
            str(d["id"]),
            str(d.get("name", d["id"])),
            None if d.get("points") is None else float(d["points"]),
            bool(d.get("once", True)),
        )
        for d in doc.get("deductions") or []
    ]
    questions = doc.get("questions")
    engine = str(doc.get("engine", "standin"))
    if engine not in ("standin", "rclpy"):
        raise RubricError(f"{path}: engine must be standin or rclpy, not {engine!r}")
    return Rubric(
        id=str(_need(doc, "id", path)),
        title=str(doc.get("title", doc["id"])),
        version=int(doc.get("version", 1)),
        path=path,
        recordings=list(doc.get("recordings") or []),
        topic=str(doc.get("topic", "/oakd/points")),
        scan_rules=(base / str(_need(doc, "scan_rules", path))),
        questions=(base / str(questions)) if questions else None,
        limits=dict(doc.get("limits") or {}),
        seed=int(doc.get("seed", 0)),
        timing=dict(doc.get("timing") or {}),
        categories=categories,
        deductions=deductions,
        engine=engine,
        ros=_ros_distro(doc, path),
    )


def _rubric_path(path: Path | str | None) -> Path:
    if path is None:
        return rubrics_dir() / "assignment1.yaml"
    path = Path(path)
    if not path.suffix and not path.exists():
        path = rubrics_dir() / f"{path}.yaml"
    return path


def _read_doc(path: Path) -> dict:
    try:
        doc = load_yaml(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise RubricError(f"{path}: no such rubric file") from exc
    except (OSError, yaml.YAMLError) as exc:
        raise RubricError(f"{path}: cannot read rubric: {exc}") from exc
    if not isinstance(doc, dict):
        raise RubricError(f"{path}: a rubric is a YAML mapping")
    return doc


def _category(cat_id: str, cat: Any, path: Path) -> Category:
    """One category and its checks, whose points must add up to its ``max_score``."""
    checks = []
    total = 0.0
    for chk in _need(cat, "checks", path, f"category {cat_id}: "):
        spec = CheckSpec(
            id=str(_need(chk, "id", path, f"category {cat_id}: ")),
            category=cat_id,
            name=str(chk.get("name", chk["id"])),
            points=float(_need(chk, "points", path, f"check {chk.get('id')}: ")),
            public=bool(chk.get("public", True)),
            self_check=bool(chk.get("self_check", False)),
            params=dict(chk.get("params") or {}),
        )
        total += spec.points
        checks.append(spec)
    max_score = float(cat.get("max_score", total))
    if abs(total - max_score) > 1e-9:
        raise RubricError(
            f"{path}: category {cat_id}: checks add up to {total}, max_score is {max_score}"
        )
    return Category(cat_id, str(cat.get("title", cat_id)), max_score, bool(cat.get("bonus")),
                    checks)


ROS_DISTROS = ("humble", "jazzy")


def _ros_distro(doc: dict, path: Path) -> str:
    ros = str(doc.get("ros", "humble")).strip().lower()
    if ros not in ROS_DISTROS:
        raise RubricError(f"{path}: ros: {ros!r} is not one of {', '.join(ROS_DISTROS)}")
    return ros


def rubric_fingerprint(rubric: Rubric) -> str:
    """A sha256 over the rubric file and the files it names (for batch resumption)."""
    import hashlib

    h = hashlib.sha256()
    for p in (rubric.path, rubric.scan_rules, rubric.questions):
        if p is not None and Path(p).is_file():
            h.update(Path(p).read_bytes())
    return h.hexdigest()
