"""The order a batch starts its submissions in: the longest expected first."""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ast_grep_py import SgNode, SgRoot

from grader.checkoff.facts import point_loop_over

# A grade's own seconds when no earlier run and no rubric is known: about the reference's
# slot at 1280x720 on 2 cores (bench/batch_class.py).
TYPICAL_SECONDS = 140.0
_TIES = {"slow code": 0, "endless loop": 1}
# Bounds on the work for one file, far past what a node has: at most _MOST calls or exits of
# one kind looked at, and the nesting read only with at most _NESTED loops and functions.
_MOST = 100
_NESTED = 500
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
    source: str  # "earlier run", "slow code", "endless loop" or "typical"
    signs: tuple[str, ...] = ()


@dataclass(frozen=True)
class Sign:
    """Something in a submission's code that says how long its grade will take.

    ``kind`` is "slow" (seconds a frame: the node spends its whole time budget) or "hang"
    (a frame that never returns: stopped after the rubric's first-frame limit at most).
    """

    kind: str
    text: str


def slow_signs(source: str) -> list[Sign]:
    """Signs in a submission's Python that its node takes seconds a frame or never returns.

    What FACTS.md finds in real submissions: clouds decoded point by point (``struct.unpack``
    in a loop, ``point_cloud2.read_points`` into lists), Python loops over the points (normals,
    clustering), sleeps; and a ``while True`` with no way out. A sign only moves a submission
    up the batch's queue; it never touches a grade.

    Args:
        source: The submission's Python, all files joined (``similarity.submission_source``).

    Returns:
        One sign per kind of pattern found, in a fixed order.
    """
    root = SgRoot(source, "python").root()
    signs: list[Sign] = []
    fors = [n for kind in ("for_statement", "for_in_clause") for n in root.find_all(kind=kind)]
    over = next((o for o in map(point_loop_over, fors) if o is not None), None)
    if over is not None:
        signs.append(Sign("slow", f"a Python loop over `{over}`"))
    calls = [(c, _callee(c)) for c in root.find_all(kind="call")]
    # Spans, not parent walks: ast-grep finds a node's parent from the root, so walking up
    # from every call would be quadratic in a hostile file's nesting.
    loops = _spans(root, _LOOPS)
    scopes = _spans(root, _SCOPES)
    # Past that many loops and functions the file is not a node a student wrote by hand; what
    # needs the nesting is not read (the order is a guess either way).
    nesting = len(loops) + len(scopes) <= _NESTED
    decodes = [(c, f) for c, f in calls if f.rsplit(".", 1)[-1] in _DECODE_CALLS][:_MOST]
    decode = next((f for c, f in decodes if _in_loop(_span(c), loops, scopes)),
                  None) if nesting else None
    if decode is not None:
        signs.append(Sign("slow", f"`{decode}` in a loop"))
    reader = next((f for _, f in calls if f.rsplit(".", 1)[-1] in _POINT_READERS), None)
    if reader is not None:
        signs.append(Sign("slow", f"`{reader}` (a Python object a point)"))
    if any(f in _SLEEPS for _, f in calls):
        signs.append(Sign("slow", "`sleep`"))
    whiles = [w for w in root.find_all(kind="while_statement") if _forever(w)] if nesting else []
    if any(_endless(w, loops, scopes) for w in whiles):
        signs.append(Sign("hang", "a `while True` with no `break`, `return` or `raise`"))
    return signs


def _callee(call: SgNode) -> str:
    fn = call.field("function")
    return fn.text().replace(" ", "") if fn is not None else ""


Span = tuple[int, int]


def _span(node: SgNode) -> Span:
    r = node.range()
    return r.start.index, r.end.index


def _spans(root: SgNode, kinds: set[str]) -> list[Span]:
    return [_span(n) for kind in sorted(kinds) for n in root.find_all(kind=kind)]


def _within(inner: Span, outer: Span) -> bool:
    return outer[0] <= inner[0] and inner[1] <= outer[1] and inner != outer


def _in_loop(at: Span, loops: list[Span], scopes: list[Span]) -> bool:
    """Whether a loop runs the code at ``at`` again and again: a loop around it with no
    function between (a function defined in a loop runs when it is called)."""
    around = [sc for sc in scopes if _within(at, sc)]
    return any(not any(_within(sc, lp) for sc in around) for lp in loops if _within(at, lp))


def _forever(loop: SgNode) -> bool:
    cond = loop.field("condition")
    return cond is not None and cond.text().strip() in ("True", "1")


def _endless(loop: SgNode, loops: list[Span], scopes: list[Span]) -> bool:
    body = loop.field("body")
    if body is None:
        return True
    inside = _span(body)
    # A body of one statement has that statement's span.
    inner_loops = [lp for lp in loops if _within(lp, inside) or lp == inside]
    inner_scopes = [sc for sc in scopes if _within(sc, inside) or sc == inside]
    for kind in ("break_statement", "return_statement", "raise_statement"):
        # A break inside a nested loop leaves that loop, not this one; a return inside a
        # nested function leaves that function.
        walls = inner_scopes + (inner_loops if kind == "break_statement" else [])
        for node in list(body.find_all(kind=kind))[:_MOST]:
            at = _span(node)
            if not any(_within(at, w) for w in walls):
                return False
    return True


def expect(keys: list[str], past: Mapping[str, Mapping[str, Any]],
           sources: Mapping[str, str], limits: Mapping[str, Any] | None = None,
           ) -> dict[str, Expected]:
    """The expected slot time of each submission.

    An earlier run's own time (its slot less what it waited on other grades' timing) when the
    batch's manifest has one for that key, even under another rubric or commit: the same
    student's node is the best guess of itself. Otherwise what the rubric's limits give a node
    of its kind: slow code spends the whole ``submission_seconds``; an endless loop is stopped
    after at most ``callback_seconds`` on top of the typical time (the median of the earlier
    runs, or ``TYPICAL_SECONDS``); anything else takes the typical time.

    Args:
        keys: The submissions to grade.
        past: The manifest's entries (key -> ``seconds``, ``held``), from any earlier run.
        sources: Key -> the submission's Python.
        limits: The rubric's ``limits`` (default: 600 s a submission, 120 s a first frame).

    Returns:
        Key -> what is expected.
    """
    limits = limits or {}
    known: dict[str, float] = {}
    for k in keys:
        e = past.get(k) or {}
        if isinstance(e.get("seconds"), (int, float)):
            known[k] = max(0.0, float(e["seconds"]) - float(e.get("held") or 0.0))
    typical = statistics.median(known.values()) if known else TYPICAL_SECONDS
    slow = max(typical, float(limits.get("submission_seconds", 600)))
    hang = typical + float(limits.get("callback_seconds", 120))
    out: dict[str, Expected] = {}
    for k in keys:
        if k in known:
            out[k] = Expected(known[k], "earlier run")
            continue
        signs = slow_signs(sources.get(k, ""))
        texts = tuple(sg.text for sg in signs)
        if any(sg.kind == "slow" for sg in signs):
            out[k] = Expected(slow, "slow code", texts)
        elif signs:
            out[k] = Expected(hang, "endless loop", texts)
        else:
            out[k] = Expected(typical, "typical")
    return out


def longest_first(keys: list[str], expected: Mapping[str, Expected]) -> list[str]:
    """The keys, the longest expected first: a long grade started last would leave the other
    slots idle while it finishes alone. Ties: slow code, then an endless loop, then the rest,
    then by key (a rubric whose limits are shorter than the typical time gives them all one
    expected time)."""
    return sorted(keys, key=lambda k: (-expected[k].seconds, _TIES.get(expected[k].source, 9), k))


def describe(expected: Mapping[str, Expected]) -> str:
    """One clause for the batch's plan line: what the order was taken from."""
    words = {"earlier run": "by an earlier run's time", "slow code": "with signs of slow code",
             "endless loop": "with an endless loop"}
    parts = [f"{n} {w}" for s, w in words.items()
             if (n := sum(1 for e in expected.values() if e.source == s))]
    if not parts:
        return "in key order (nothing known of their times)"
    return "the longest expected first (" + ", ".join(parts) + ")"
