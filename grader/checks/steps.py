"""What a check's measure, verdict and words steps hand on, and the result made of them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from grader.checks.base import CheckResult


@dataclass
class Words:
    """A check's sentences: its output text and the items it puts before a TA."""

    output: str
    review: list[dict[str, Any]] = field(default_factory=list)  # {"item", "why"}
    interpretations: list[dict[str, Any]] = field(default_factory=list)  # how returns were read


@dataclass
class ProbeSummary:
    """A method-level probe as read (evidence only): its sentence and its entries."""

    text: str
    details: dict[str, Any]
    interpretations: list[dict[str, Any]]
    review: list[dict[str, Any]]


@dataclass
class Verdict:
    """What a check's rubric line decides: at the least, the score out of the maximum."""

    score: float
    max_score: float


def scored(check_id: str, category: str, name: str, verdict: Verdict, words: Words,
           details: dict[str, Any]) -> CheckResult:
    """One check's result from its verdict, its words and its evidence.

    Args:
        check_id: The rubric's check id.
        category: The rubric's category id.
        name: The human title.
        verdict: The score out of the maximum.
        words: The output and the TA's entries.
        details: JSON-able evidence for the report.

    Returns:
        The result.
    """
    return CheckResult(check_id, category, name, verdict.score, verdict.max_score, words.output,
                       details, words.review, words.interpretations)


def never_ran(problem: str, measured: str, probe: ProbeSummary | None = None) -> Words:
    """The words of a check whose node never ran: why, what would have been measured, 0.

    Args:
        problem: Why the node never ran (``run_problem``'s sentence).
        measured: What the check measures.
        probe: The check's probe, whose entries still go before the TA.

    Returns:
        The words.
    """
    if probe is None:
        return Words(f"{problem} {measured} Score 0.")
    return Words(f"{problem} {measured} Score 0.", list(probe.review),
                 list(probe.interpretations))
