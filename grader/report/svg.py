"""Inline SVG charts for the report: timing bars, top-down cylinder plots, the hue strip."""

from __future__ import annotations

import colorsys
import math
from collections.abc import Sequence
from html import escape
from typing import Any

COLORS = {"red": "#d62728", "green": "#2ca02c", "blue": "#1f77b4", "pink": "#e377c2",
          None: "#555555"}


def _f(x: float) -> str:
    return f"{x:.1f}"


def timing_chart(durations: Sequence[float], period: float, reference: Sequence[float] | None,
                 dropped: Sequence[int] = (), title: str = "", stretch: float = 1.0) -> str:
    """Per-frame callback time as bars, the 0.5x period as a line, dropped frames marked.

    Args:
        durations: Seconds per frame (the student's callback).
        period: Seconds between clouds at the playback rate.
        reference: The reference's seconds on the same frames, drawn as ticks (or None).
        dropped: Indices of frames the simulated queue dropped.
        title: Accessible title.
        stretch: How much slower than nominal this machine ran the reference (below 1:
            faster); the period is also drawn scaled by it (the budget the lag check used).

    Returns:
        An ``<svg>`` element.
    """
    n = max(len(durations), len(reference or []), 1)
    w, h, left, bottom, top = 640, 220, 48, 28, 12
    vals = list(durations) + list(reference or []) + [period * max(stretch, 1.0)]
    ymax = max(max(vals) * 1.15, 1e-3)
    bw = (w - left - 10) / n

    def y(v: float) -> float:
        return top + (h - top - bottom) * (1 - min(v, ymax) / ymax)

    parts = [f'<svg class="chart" viewBox="0 0 {w} {h}" role="img" aria-label="{escape(title)}">',
             f"<title>{escape(title)}</title>",
             f'<line x1="{left}" y1="{_f(y(0))}" x2="{w - 5}" y2="{_f(y(0))}" class="axis"/>']
    for k in range(5):
        v = ymax * k / 4
        parts.append(f'<text x="{left - 4}" y="{_f(y(v) + 4)}" class="tick" text-anchor="end">'
                     f"{v * 1000:.0f}</text>")
    parts.append(f'<text x="4" y="{top + 4}" class="tick">ms</text>')
    drop = set(dropped)
    for i, d in enumerate(durations):
        x = left + i * bw + bw * 0.15
        cls = "bar over" if d > period else "bar"
        parts.append(f'<rect x="{_f(x)}" y="{_f(y(d))}" width="{_f(bw * 0.5)}" '
                     f'height="{_f(y(0) - y(d))}" class="{cls}"><title>frame {i}: '
                     f"{d * 1000:.0f} ms</title></rect>")
        if i in drop:
            parts.append(f'<text x="{_f(x + bw * 0.25)}" y="{_f(y(d) - 3)}" class="drop" '
                         f'text-anchor="middle">✕</text>')
        parts.append(f'<text x="{_f(x + bw * 0.25)}" y="{h - 12}" class="tick" '
                     f'text-anchor="middle">{i}</text>')
    for i, d in enumerate(reference or []):
        x = left + i * bw + bw * 0.7
        parts.append(f'<rect x="{_f(x)}" y="{_f(y(d))}" width="{_f(bw * 0.2)}" '
                     f'height="{_f(y(0) - y(d))}" class="ref"><title>reference frame {i}: '
                     f"{d * 1000:.0f} ms</title></rect>")
    parts.append(f'<line x1="{left}" y1="{_f(y(period))}" x2="{w - 5}" y2="{_f(y(period))}" '
                 f'class="limit"/><text x="{w - 8}" y="{_f(y(period) - 4)}" class="tick" '
                 f'text-anchor="end">period at 0.5x: {period * 1000:.0f} ms</text>')
    if abs(stretch - 1.0) > 0.005:
        ys = y(period * stretch)
        parts.append(f'<line x1="{left}" y1="{_f(ys)}" x2="{w - 5}" y2="{_f(ys)}" class="limit '
                     f'stretched"/><text x="{w - 8}" y="{_f(ys - 4)}" class="tick" '
                     f'text-anchor="end">× {stretch:.2f} on this '
                     f'{"slower" if stretch > 1 else "faster"} machine: '
                     f'{period * stretch * 1000:.0f} ms</text>')
    parts.append(f'<text x="{left + (w - left) / 2}" y="{h - 1}" class="tick" '
                 f'text-anchor="middle">frame</text>')
    parts.append("</svg>")
    return "".join(parts)


def topdown(truth: list[dict[str, Any]], detections: list[dict[str, Any]],
            title: str, span: tuple[float, float, float, float] | None = None) -> str:
    """A top-down (x–z) plot: truth circles at their true radius, detections over them.

    Args:
        truth: ``{x, z, r, color, eligible, missed}`` per truth cylinder.
        detections: ``{x, z, r, label, false_positive, weight}`` per detection.
        title: Accessible title (the frame).
        span: ``(xmin, xmax, zmin, zmax)`` in metres; fitted to the content when None.

    Returns:
        An ``<svg>`` element (camera at the bottom, z forward up the page).
    """
    pts = [(t["x"], t["z"]) for t in truth] + [(d["x"], d["z"]) for d in detections
                                                  if _finite(d.get("x"), d.get("z"))]
    if span is None:
        xs = [p[0] for p in pts] or [0.0]
        zs = [p[1] for p in pts] or [1.0]
        xmin, xmax = min(min(xs) - 0.3, -0.5), max(max(xs) + 0.3, 0.5)
        zmin, zmax = 0.0, max(max(zs) + 0.3, 1.0)
    else:
        xmin, xmax, zmin, zmax = span
    w = 200
    scale = w / (xmax - xmin)
    h = int((zmax - zmin) * scale) + 16

    def px(x: float) -> float:
        return (x - xmin) * scale

    def pz(z: float) -> float:
        return h - 16 - (z - zmin) * scale

    parts = [f'<svg class="topdown" viewBox="0 0 {w} {h}" role="img" aria-label="{escape(title)}">',
             f"<title>{escape(title)}</title>",
             f'<rect x="0" y="0" width="{w}" height="{h - 16}" class="plotbg"/>']
    step = 0.5
    z = math.ceil(zmin / step) * step
    while z <= zmax:
        parts.append(f'<line x1="0" y1="{_f(pz(z))}" x2="{w}" y2="{_f(pz(z))}" class="grid"/>'
                     f'<text x="2" y="{_f(pz(z) - 2)}" class="tick">z {z:g}</text>')
        z += step
    parts.append(f'<polygon points="{_f(px(0))},{_f(pz(zmin))} {_f(px(0) - 5)},{_f(pz(zmin) + 8)} '
                 f'{_f(px(0) + 5)},{_f(pz(zmin) + 8)}" class="camera"><title>camera</title></polygon>')
    for t in truth:
        c = COLORS.get(t.get("color"), "#555")
        cls = "truth" + ("" if t.get("eligible", True) else " ineligible")
        r = max(t["r"] * scale, 1.5)
        parts.append(f'<circle cx="{_f(px(t["x"]))}" cy="{_f(pz(t["z"]))}" r="{_f(r)}" '
                     f'class="{cls}" style="stroke:{c}"><title>truth {escape(str(t.get("color")))}'
                     f' x {t["x"]:+.2f} z {t["z"]:.2f} r {t["r"] * 100:.1f} cm</title></circle>')
        if t.get("missed"):
            parts.append(f'<text x="{_f(px(t["x"]) + r + 2)}" y="{_f(pz(t["z"]) + 3)}" '
                         f'class="miss">missed</text>')
    for d in detections:
        if not _finite(d.get("x"), d.get("z")):
            continue
        c = COLORS.get(d.get("label"), "#222")
        x, z = px(d["x"]), pz(d["z"])
        r = max(float(d.get("r") or 0.0) * scale, 1.5)
        parts.append(f'<circle cx="{_f(x)}" cy="{_f(z)}" r="{_f(r)}" class="det" style="stroke:{c}">'
                     f'<title>detection {escape(str(d.get("label")))} x {d["x"]:+.2f} z '
                     f'{d["z"]:.2f}</title></circle>'
                     f'<path d="M{_f(x - 3)},{_f(z)}h6M{_f(x)},{_f(z - 3)}v6" class="cross"/>')
        if d.get("false_positive"):
            parts.append(f'<text x="{_f(x + r + 2)}" y="{_f(z + 3)}" class="fp">false +</text>')
    parts.append(f'<text x="{w / 2}" y="{h - 3}" class="tick" text-anchor="middle">'
                 f"x {xmin:+.1f} … {xmax:+.1f} m</text></svg>")
    return "".join(parts)


def _finite(*vals: Any) -> bool:
    try:
        return all(v is not None and math.isfinite(float(v)) for v in vals)
    except (TypeError, ValueError):
        return False


def hue_strip(thresholds: list[dict[str, Any]], points: list[dict[str, Any]],
              bands: list[dict[str, Any]] | None = None) -> str:
    """A 0–360° hue strip with the submission's thresholds as ticks and cylinders as dots.

    Args:
        thresholds: ``{value, line}`` per number in a hue test of the code.
        points: ``{h, color, label}`` per cylinder (measured mean hue).
        bands: ``{line, lo, hi}`` per hue range a test accepts, as read off the code (a
            wrapped test gives two), drawn as bars under the strip.

    Returns:
        An ``<svg>`` element.
    """
    w, h = 640, 96
    left, right = 10, 10
    span = w - left - right

    def x(v: float) -> float:
        return left + span * (v % 360.0) / 360.0

    parts = [f'<svg class="chart" viewBox="0 0 {w} {h}" role="img" aria-label="hue strip">',
             "<title>hue strip: thresholds and measured cylinder hues</title>"]
    for k in range(72):
        r, g, b = colorsys.hsv_to_rgb(k / 72.0, 0.75, 0.95)
        parts.append(f'<rect x="{_f(left + span * k / 72)}" y="30" width="{_f(span / 72 + 0.6)}" '
                     f'height="18" style="fill:rgb({int(r * 255)},{int(g * 255)},{int(b * 255)})"/>')
    for b in bands or []:
        x0, x1 = left + span * b["lo"] / 360.0, left + span * b["hi"] / 360.0
        parts.append(f'<rect x="{_f(x0)}" y="49" width="{_f(max(1.0, x1 - x0))}" height="4" '
                     f'class="band"><title>line {b.get("line")} accepts {b["lo"]:g}–{b["hi"]:g}°'
                     '</title></rect>')
    for v in (0, 60, 120, 180, 240, 300, 360):
        parts.append(f'<text x="{_f(left + span * v / 360)}" y="62" class="tick" '
                     f'text-anchor="middle">{v}°</text>')
    last = -1e9
    row = 0
    for t in sorted(thresholds, key=lambda t: t["value"]):
        tx = x(t["value"])
        row = (row + 1) % 2 if tx - last < 22 else 0  # stagger labels that would overlap
        last = tx
        parts.append(f'<line x1="{_f(tx)}" y1="24" x2="{_f(tx)}" y2="52" '
                     f'class="thr"><title>threshold {t["value"]:g}° (line {t.get("line")})'
                     f'</title></line><text x="{_f(tx)}" y="{20 - 10 * row}" class="tick" '
                     f'text-anchor="middle">{t["value"]:g}</text>')
    for i, p in enumerate(points):
        c = COLORS.get(p.get("color"), "#333")
        cy = 78 + (i % 3) * 6
        parts.append(f'<circle cx="{_f(x(p["h"]))}" cy="{cy}" r="4" style="fill:{c}" '
                     f'class="dot"><title>{escape(str(p.get("color")))} cylinder: H {p["h"]:.0f}° '
                     f'labelled {escape(str(p.get("label")))}</title></circle>')
    parts.append("</svg>")
    return "".join(parts)
