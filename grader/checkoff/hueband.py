"""Hue bands read off a student's comparison: one-sided, two-sided, chained and wrapped."""

from __future__ import annotations

import ast
import math
import re

# (low, high, low included, high included); low may be -inf and high +inf.
Interval = tuple[float, float, bool, bool]
Bands = list[Interval]

HUE_NAMES = frozenset({"h", "hue", "H", "h_deg", "hue_deg", "hh", "mean_h", "mean_hue", "avg_h"})
_HSV_HUE = re.compile(r"hsv\w*\[(?:\.\.\.,\s*|:,\s*)?0\]")
_INF = math.inf
_ALL: Bands = [(-_INF, _INF, False, False)]


class _Any:
    """A condition that does not involve the hue (it neither accepts nor rejects a hue)."""


ANY = _Any()
_Result = Bands | _Any | None  # None: involves the hue in a way we cannot read


def is_hue(node: ast.AST) -> bool:
    """Whether an expression is the hue: ``h``, ``self.hue``, ``hsv[0]``, ``float(h)``, ``h[i]``."""
    if isinstance(node, ast.Name):
        return node.id in HUE_NAMES
    if isinstance(node, ast.Attribute):
        return node.attr in HUE_NAMES
    if isinstance(node, ast.Subscript):
        return is_hue(node.value) or bool(_HSV_HUE.search(ast.unparse(node)))
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and len(node.args) == 1:
        return node.func.id in ("float", "int", "abs") and is_hue(node.args[0])
    return False


def mentions_hue(node: ast.AST) -> bool:
    """Whether the hue appears anywhere in an expression."""
    return any(is_hue(n) for n in ast.walk(node))


def constant(node: ast.AST) -> float | None:
    """A number written with literals only (``335``, ``-1``, ``340 / 2``), else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
            and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = constant(node.operand)
        return None if v is None else (-v if isinstance(node.op, ast.USub) else v)
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
        a, b = constant(node.left), constant(node.right)
        if a is None or b is None or (isinstance(node.op, ast.Div) and b == 0):
            return None
        ops = {ast.Add: a + b, ast.Sub: a - b, ast.Mult: a * b}
        return ops[type(node.op)] if type(node.op) in ops else a / b
    return None


def _normal(bands: Bands) -> Bands:
    out: list[Interval] = []
    for lo, hi, lc, hc in sorted(bands, key=lambda b: (b[0], not b[2])):
        if lo > hi or (lo == hi and not (lc and hc)):
            continue
        if out and (lo < out[-1][1] or (lo == out[-1][1] and (out[-1][3] or lc))):
            plo, phi, plc, phc = out[-1]
            if hi > phi or (hi == phi and hc):
                out[-1] = (plo, hi, plc, hc if hi > phi else (phc or hc))
            continue
        out.append((lo, hi, lc, hc))
    return out


def intersect(a: Bands, b: Bands) -> Bands:
    """Hues in both."""
    out = []
    for alo, ahi, alc, ahc in a:
        for blo, bhi, blc, bhc in b:
            lo, lc = (alo, alc) if alo > blo else (blo, blc) if blo > alo else (alo, alc and blc)
            hi, hc = (ahi, ahc) if ahi < bhi else (bhi, bhc) if bhi < ahi else (ahi, ahc and bhc)
            out.append((lo, hi, lc, hc))
    return _normal(out)


def union(a: Bands, b: Bands) -> Bands:
    """Hues in either."""
    return _normal(list(a) + list(b))


def complement(a: Bands) -> Bands:
    """Hues in neither."""
    out: Bands = list(_ALL)
    for lo, hi, lc, hc in a:
        out = intersect(out, [(-_INF, lo, False, not lc), (hi, _INF, not hc, False)])
    return out


def _side(op: ast.cmpop, value: float, hue_left: bool) -> Bands | None:
    # `h < a` and `a > h` say the same thing; flip the operator when the hue is on the right.
    flip = {ast.Lt: ast.Gt, ast.Gt: ast.Lt, ast.LtE: ast.GtE, ast.GtE: ast.LtE}
    kind = type(op) if hue_left else flip.get(type(op))
    if kind is ast.Lt:
        return [(-_INF, value, False, False)]
    if kind is ast.LtE:
        return [(-_INF, value, False, True)]
    if kind is ast.Gt:
        return [(value, _INF, False, False)]
    if kind is ast.GtE:
        return [(value, _INF, True, False)]
    return None


def _compare(node: ast.Compare) -> _Result:
    operands = [node.left, *node.comparators]
    acc: Bands = list(_ALL)
    touched = False
    for left, op, right in zip(operands, node.ops, operands[1:]):
        lh, rh = is_hue(left), is_hue(right)
        if not (lh or rh):
            if mentions_hue(left) or mentions_hue(right):
                return None  # e.g. abs(h - 340) < 20: a band, but not one we read
            continue
        v = constant(right if lh else left)
        band = None if v is None or (lh and rh) else _side(op, v, lh)
        if band is None:
            return None  # compared with a name or with ==: the code does not say where
        acc, touched = intersect(acc, band), True
    return acc if touched else ANY


def _combine(parts: list[_Result], both: bool) -> _Result:
    if any(p is None for p in parts):
        return None
    bands = [p for p in parts if not isinstance(p, _Any)]
    if not bands:
        return ANY
    if not both and len(bands) < len(parts):
        return None  # `h < 20 or s < 0.1`: something besides the hue can accept
    acc = bands[0]
    for b in bands[1:]:
        acc = intersect(acc, b) if both else union(acc, b)
    return acc


def _eval(node: ast.AST) -> _Result:
    if isinstance(node, ast.Compare):
        return _compare(node)
    if isinstance(node, ast.BoolOp):
        return _combine([_eval(v) for v in node.values], isinstance(node.op, ast.And))
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.BitAnd, ast.BitOr)):
        return _combine([_eval(node.left), _eval(node.right)], isinstance(node.op, ast.BitAnd))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.Invert)):
        inner = _eval(node.operand)
        return inner if inner is None or isinstance(inner, _Any) else complement(inner)
    if isinstance(node, ast.Call) and isinstance(node.func, (ast.Attribute, ast.Name)):
        fn = node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id
        if fn in ("logical_and", "logical_or") and len(node.args) >= 2 and not node.keywords:
            return _combine([_eval(a) for a in node.args], fn == "logical_and")
    return None if mentions_hue(node) else ANY


def read_bands(text: str) -> Bands | None:
    """The hues a condition accepts, read off its source text.

    Args:
        text: A Python expression (``hue < 20.0 or hue >= 335.0``, ``35 <= h < 85``,
            ``(h > 300) & (h < 345)``); an ``if``/``elif``/``while`` line is accepted too.

    Returns:
        The accepted hues as sorted, disjoint intervals, or None when the condition involves the
        hue in a way its literals do not settle (a bound held in a variable, ``==``, arithmetic
        on the hue, or an ``or`` with a condition on something else).
    """
    t = text.strip()
    t = re.sub(r"^(?:el)?if\s+|^while\s+", "", t)
    t = re.sub(r":\s*(?:#.*)?$", "", t)
    try:
        tree = ast.parse(f"({t})", mode="eval")
    except SyntaxError:
        return None
    res = _eval(tree.body)
    return None if res is None or isinstance(res, _Any) else res


def contains(bands: Bands, h: float) -> bool:
    """Whether a hue is inside the bands."""
    return any((lo < h or (lc and lo == h)) and (h < hi or (hc and h == hi))
               for lo, hi, lc, hc in bands)


def describe(bands: Bands) -> str:
    """The bands in words: ``below 20 or from 335 up``, ``from 35 to below 85``."""
    words = []
    for lo, hi, lc, hc in bands:
        if lo == -_INF and hi == _INF:
            words.append("any hue")
        elif lo == -_INF:
            words.append(f"{'up to' if hc else 'below'} {hi:g}")
        elif hi == _INF:
            words.append(f"{'from' if lc else 'above'} {lo:g} up")
        else:
            words.append(f"{'from' if lc else 'above'} {lo:g} to {'' if hc else 'below '}{hi:g}")
    return " or ".join(words) if words else "no hue at all"
