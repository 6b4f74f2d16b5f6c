"""The order a batch starts its submissions in: the longest expected first."""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ast_grep_py import SgNode, SgRoot

from grader.checkoff.facts import point_loop_over

# A grade's own seconds when no earlier run is known: about the reference's slot at 1280x720
# on 2 cores (bench/batch_class.py). Only the ratio to SLOW_FACTOR x it matters for the order.
TYPICAL_SECONDS = 140.0
# How much longer than typical a node with a sign of slow code is expected to take: the
# class bench's three slow nodes took 4-6x the reference's slot.
SLOW_FACTOR = 4.0
_DECODE_CALLS = {"unpack", "unpack_from", "iter_unpack"}
_POINT_READERS = {"read_points", "read_points_list"}
_SLEEPS = {"time.sleep", "sleep"}
_LOOPS = {"for_statement", "while_statement", "for_in_clause", "list_comprehension",
          "generator_expression"}
_SCOPES = {"function_definition", "class_definition", "lambda"}


@dataclass(frozen=True)
class Expected:
    """How long a submission's grade is expected to hold its slot, and from what."""

    seconds: float
    source: str  # "earlier run", "code" (a sign of slow code) or "typical"
    signs: tuple[str, ...] = ()


def slow_signs(source: str) -> list[str]:
    """Signs in a submission's Python that its node takes seconds a frame (or never returns).

    What FACTS.md finds in real submissions: clouds decoded point by point (``struct.unpack``
    in a loop, ``point_cloud2.read_points`` into lists), Python loops over the points (normals,
    clustering), sleeps, and a ``while True`` with no way out. A sign only moves a submission
    up the batch's queue; it never touches a grade.

    Args:
        source: The submission's Python, all files joined (``similarity.submission_source``).

    Returns:
        Short descriptions, one per kind of sign found, in a fixed order.
    """
    root = SgRoot(source, "python").root()
    signs: list[str] = []
    loops = [n for kind in ("for_statement", "for_in_clause") for n in root.find_all(kind=kind)]
    over = next((o for o in map(point_loop_over, loops) if o is not None), None)
    if over is not None:
        signs.append(f"a Python loop over `{over}`")
    calls = [(c, _callee(c)) for c in root.find_all(kind="call")]
    decode = next((f for c, f in calls if f.rsplit(".", 1)[-1] in _DECODE_CALLS
                   and _inside_loop(c)), None)
    if decode is not None:
        signs.append(f"`{decode}` in a loop")
    reader = next((f for _, f in calls if f.rsplit(".", 1)[-1] in _POINT_READERS), None)
    if reader is not None:
        signs.append(f"`{reader}` (a Python object a point)")
    if any(f in _SLEEPS for _, f in calls):
        signs.append("`sleep`")
    if any(_endless(w) for w in root.find_all(kind="while_statement")):
        signs.append("a `while True` with no `break` or `return`")
    return signs


def _callee(call: SgNode) -> str:
    fn = call.field("function")
    return fn.text().replace(" ", "") if fn is not None else ""


def _inside_loop(node: SgNode) -> bool:
    for a in node.ancestors():
        if a.kind() in _SCOPES:
            return False
        if a.kind() in _LOOPS:
            return True
    return False


def _endless(loop: SgNode) -> bool:
    cond = loop.field("condition")
    if cond is None or cond.text().strip() not in ("True", "1"):
        return False
    body = loop.field("body")
    return body is None or not any(_exits(body, kind) for kind in
                                   ("break_statement", "return_statement", "raise_statement"))


def _exits(body: SgNode, kind: str) -> bool:
    # A break inside a nested loop leaves that loop, not this one; a return inside a nested
    # function leaves that function.
    for node in body.find_all(kind=kind):
        for a in node.ancestors():
            if a == body:
                return True
            if a.kind() in _SCOPES or (kind == "break_statement" and a.kind() in _LOOPS):
                break
    return False


def expect(keys: list[str], past: Mapping[str, Mapping[str, Any]],
           sources: Mapping[str, str]) -> dict[str, Expected]:
    """The expected slot time of each submission.

    An earlier run's own time (its slot less what it waited on other grades' timing) when the
    batch's manifest has one for that key, even under another rubric or commit: the same
    student's node is the best guess of itself. Otherwise the typical time (the median of the
    earlier runs, or ``TYPICAL_SECONDS``), ``SLOW_FACTOR`` times it for code with a sign of
    slowness.

    Args:
        keys: The submissions to grade.
        past: The manifest's entries (key -> ``seconds``, ``held``), from any earlier run.
        sources: Key -> the submission's Python.

    Returns:
        Key -> what is expected.
    """
    known: dict[str, float] = {}
    for k in keys:
        e = past.get(k) or {}
        if isinstance(e.get("seconds"), (int, float)):
            known[k] = max(0.0, float(e["seconds"]) - float(e.get("held") or 0.0))
    typical = statistics.median(known.values()) if known else TYPICAL_SECONDS
    out: dict[str, Expected] = {}
    for k in keys:
        if k in known:
            out[k] = Expected(known[k], "earlier run")
            continue
        signs = tuple(slow_signs(sources.get(k, "")))
        out[k] = (Expected(SLOW_FACTOR * typical, "code", signs) if signs
                  else Expected(typical, "typical"))
    return out


def longest_first(keys: list[str], expected: Mapping[str, Expected]) -> list[str]:
    """The keys, the longest expected first (ties by key): a long grade started last would
    leave the other slots idle while it finishes alone."""
    return sorted(keys, key=lambda k: (-expected[k].seconds, k))


def describe(expected: Mapping[str, Expected]) -> str:
    """One clause for the batch's plan line: what the order was taken from."""
    by = {s: sum(1 for e in expected.values() if e.source == s)
          for s in ("earlier run", "code")}
    parts = []
    if by["earlier run"]:
        parts.append(f"{by['earlier run']} by an earlier run's time")
    if by["code"]:
        parts.append(f"{by['code']} by signs of slow code")
    if not parts:
        return "in key order (nothing known of their times)"
    return "the longest expected first (" + ", ".join(parts) + ")"
