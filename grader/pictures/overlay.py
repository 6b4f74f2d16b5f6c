"""What is drawn on a frame's picture (tints, dots, cylinder outlines, a reason) and the drawing."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from PIL import Image, ImageDraw

from grader.pictures import text
from grader.pictures.camera import Camera
from grader.pictures.view import NO_DEPTH, View, project_inside

# Named colours as the report's SVGs draw them, so a picture and a plot agree.
NAMED = {"red": (214, 39, 40), "green": (44, 160, 44), "blue": (31, 119, 180),
         "pink": (227, 119, 194)}
UNKNOWN = (200, 200, 200)
PARTIAL = (255, 220, 0)  # a part-credit marker's dashes and its line to the true centre
RING = 16  # points per rim circle of a cylinder silhouette
_ANGLES = np.linspace(0.0, 2 * math.pi, RING, endpoint=False)[:, None]
_COS, _SIN = np.cos(_ANGLES), np.sin(_ANGLES)
_PIXEL = np.dtype((np.void, 3))
DIRECTIONS = 64  # support directions a silhouette's hull is read off (5.6 degrees apart)
_TURN = np.linspace(0.0, 2 * math.pi, DIRECTIONS, endpoint=False)
_DIRECTIONS = np.stack([np.cos(_TURN), np.sin(_TURN)])
MIN_H, MAX_H = 0.02, 3.0  # a marker's height is clamped to this, so a 0 or 1e9 scale still draws


@dataclass
class Tint:
    """Points of a :class:`View` shown in a colour.

    ``points`` is a flag per view point (bool) or the view points' positions (integers):
    the view's points, not the input cloud's, so every test behind a tint (plane
    membership, box) runs on the pixels the picture keeps.
    """

    points: np.ndarray
    rgb: tuple[int, int, int]
    alpha: float = 0.5


@dataclass
class Dots:
    """Points (not necessarily input points, e.g. a voxelized stage) drawn as dots."""

    xyz: np.ndarray
    rgb: tuple[int, int, int]


@dataclass
class Outline:
    """A cylinder's silhouette: ``center`` at mid-height, ``axis`` its direction."""

    center: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float
    height: float
    rgb: tuple[int, int, int]
    label: str = ""
    width: int = 2
    fill: bool = False  # a translucent fill (the student's markers), or an outline (the truth)
    # A marker matched for part credit: drawn dashed and pale, with a line from its centre to
    # the true centre it is off from (``link``), so it is told apart from a full match.
    partial: bool = False
    link: tuple[float, float, float] | None = None


@dataclass
class Overlay:
    """Everything drawn on one frame, bottom to top: tints, dots, outlines, then the reason.

    A pixel shows one tint, the last listed that covers it (tints are painted, not stacked).
    """

    view: View | None = None  # the points the tints' masks flag (None: no tints)
    tints: list[Tint] = field(default_factory=list)
    dots: list[Dots] = field(default_factory=list)
    outlines: list[Outline] = field(default_factory=list)
    reason: str = ""  # one line at the bottom (a failed frame's why)
    note: str = ""  # one line at the top (e.g. "no pixel grid: a virtual camera")
    half_notes: list[str] = field(default_factory=list)  # the part-credit markers, in words


def colour_of(name: str | None) -> tuple[int, int, int]:
    """The drawing colour of a cylinder colour name (grey when unknown)."""
    return NAMED.get(name or "", UNKNOWN)


def draw(view: View, overlay: Overlay) -> Image.Image:
    """Draw a frame's picture.

    Args:
        view: The frame at the picture's resolution (the one ``overlay.view`` was made on,
            if it has tints).
        overlay: What to draw on it.

    Returns:
        An RGB image.
    """
    pic = _paint(view, overlay)
    small = view.small
    # A small cloud (the bundled 320x180) is enlarged by whole pixels, so lines and text are
    # drawn as crisply as on a full-resolution frame.
    up = max(1, view.max_width // pic.width)
    if up > 1:
        pic = pic.resize((pic.width * up, pic.height * up), Image.Resampling.NEAREST)
        small = Camera(small.fx * up, small.fy * up, (small.cx + 0.5) * up - 0.5,
                       (small.cy + 0.5) * up - 0.5, pic.width, pic.height, small.organized)
    size = max(10, pic.width // 48)
    labels = []
    pen = ImageDraw.Draw(pic)
    ink = ImageDraw.Draw(pic, "RGBA")  # blends translucent colours into the RGB picture
    for o, poly in zip(overlay.outlines, silhouettes(small, overlay.outlines)):
        if len(poly) < 3:
            continue
        xs = [p[0] for p in poly]
        ys = [p[1] for p in poly]
        _outline(pen, ink, poly, o)
        if o.link is not None:
            _link(pen, small, o)
        if o.label:
            # The truth is labelled above its outline, the student's markers below theirs.
            labels.append((min(xs), max(ys) if o.fill else min(ys), o))
    h = text.height(size)
    for x, y, o in labels:
        label = text.one_line(o.label)
        tw = text.width(label, size)
        x = max(1.0, min(x, pic.width - tw - 1))
        y = y + 2 if o.fill else y - h - 3
        y = max(1.0, min(y, pic.height - h - 1))
        # A dark chip under the label: as legible as a stroked outline at a quarter of the cost.
        pen.rectangle((x - 1, y, x + tw + 1, y + h + 1), fill=(0, 0, 0))
        text.draw_text(pen, (x, y), label, o.rgb, size)
    for line, top in ((overlay.note, True), (overlay.reason, False)):
        if line:
            _band(pen, pic, text.one_line(line), size, top)
    return pic


def _paint(view: View, overlay: Overlay) -> Image.Image:
    """The view's image with holes, tints and dots painted: each pixel gets one ink.

    Each pixel's ink is a code (later tints and dots overwrite earlier ones). Opaque inks (the
    dots) are few pixels, written into the array; translucent ones cover much of the picture
    and are blended by Pillow in C, one blend and one 1-bit masked paste per alpha (a
    per-pixel alpha paste costs three times more, NumPy's (N, 3) row gathers ten).
    """
    h, w = view.shape
    img = view.image()
    inks: list[tuple[tuple[int, int, int], float]] = []
    spots: dict[int, np.ndarray] = {}  # where an opaque ink may be: its candidate pixels
    holes = view.holes()
    if holes is not None:
        # The holes' flags are the first ink's codes (a new array: the view keeps none).
        codes = holes.view(np.uint8)
        inks.append(((0, 0, 0), 1.0 - NO_DEPTH))  # dimmed: blended towards black
    else:
        codes = np.zeros(h * w, np.uint8)

    def ink(rgb: tuple[int, int, int], alpha: float, at: np.ndarray) -> None:
        inks.append((tuple(int(c) for c in rgb), min(1.0, max(0.0, float(alpha)))))
        codes[at] = len(inks)
        if inks[-1][1] >= 1.0:
            spots[len(inks)] = at

    if overlay.tints and overlay.view is not view:
        raise ValueError("an overlay's tints flag the points of its own view; draw it on that")
    pix = view.pixels()
    for t in overlay.tints[:200]:  # codes are bytes; an overlay never has nearly this many
        at = _points(t.points, len(view))
        if pix is not None:
            at = pix[at]
            at = at[at >= 0]
        if at.dtype == bool and (t.alpha >= 1.0 or not at.any()):
            at = np.flatnonzero(at)  # an opaque ink keeps its positions (see spots)
        if len(at):
            ink(t.rgb, t.alpha, at)
    for d in overlay.dots[:20]:
        xyz = np.asarray(d.xyz, np.float32).reshape(-1, 3)
        if not len(xyz):
            continue
        ui, vi, _ = project_inside(*view.small.project(xyz), view.small)
        # A dark rim under a bright centre keeps a dot visible on any background.
        rim = np.concatenate([vi * w + np.minimum(ui + 1, w - 1),
                              np.minimum(vi + 1, h - 1) * w + ui])
        ink((0, 0, 0), 1.0, rim)
        ink(d.rgb, 1.0, vi * w + ui)
    # Each pixel's three bytes as one item: scattering whole pixels beats (N, 3) rows.
    pixels = img.reshape(-1).view(_PIXEL)
    for k, at in spots.items():
        rgb = np.array(inks[k - 1][0], np.uint8).view(_PIXEL)[0]
        pixels[at[codes[at] == k]] = rgb  # the pixels no later ink took
    pic = Image.fromarray(img, "RGB")
    alphas = sorted({a for _, a in inks if 0.0 < a < 1.0})
    if not alphas:
        return pic
    layer = Image.frombuffer("P", (w, h), codes, "raw", "P", 0, 1)
    layer.putpalette([0, 0, 0] + [c for rgb, _ in inks for c in rgb])
    colour = layer.convert("RGB")
    byte = Image.frombuffer("L", (w, h), codes, "raw", "L", 0, 1)
    for alpha in alphas:
        lut = [0] + [255 if a == alpha else 0 for _, a in inks]
        mask = byte.point(lut + [0] * (256 - len(lut)), "1")
        pic.paste(Image.blend(pic, colour, alpha), (0, 0), mask)
    return pic


def _points(points: np.ndarray, n: int) -> np.ndarray:
    """A tint's points checked against a view of ``n`` points: a mask, or positions."""
    p = np.asarray(points).reshape(-1)
    if p.dtype == bool:
        if len(p) != n:
            raise ValueError(f"a tint flags {len(p)} points, its view has {n}")
        return p
    p = p.astype(np.int64, copy=False)
    if len(p) and (p.min() < 0 or p.max() >= n):
        raise ValueError(f"a tint names points outside its view of {n}")
    return p


def _outline(pen: ImageDraw.ImageDraw, ink: ImageDraw.ImageDraw,
             poly: list[tuple[float, float]], o: Outline) -> None:
    if not o.fill:
        # The truth: an opaque line on a dark rim.
        pen.polygon(poly, outline=(0, 0, 0), width=o.width + 2)
        pen.polygon(poly, outline=o.rgb, width=o.width)
        return
    if o.partial:
        # Part credit: a paler fill under a dashed rim (black and the marker's colour), unlike
        # a full match's solid one.
        ink.polygon(poly, fill=(*o.rgb, 35))
        ring = [*poly, poly[0]]
        for k, (a, b) in enumerate(zip(ring, ring[1:])):
            pen.line((a, b), fill=(0, 0, 0) if k % 2 else PARTIAL, width=o.width + 1)
        return
    # A marker: translucent fill blended straight into the picture by the RGBA pen.
    ink.polygon(poly, fill=(*o.rgb, 70), outline=(*o.rgb, 255), width=o.width)


def _link(pen: ImageDraw.ImageDraw, cam: Camera, o: Outline) -> None:
    """A line from a part-credit marker's centre to the true centre, ending in a dot."""
    try:
        pts = np.array([list(map(float, o.center)), list(map(float, o.link or ()))], float)
    except (TypeError, ValueError):
        return
    if pts.shape != (2, 3):
        return
    u, v, ok = cam.project(pts)
    if not ok.all():
        return
    a, b = (float(u[0]), float(v[0])), (float(u[1]), float(v[1]))
    pen.line((a, b), fill=(0, 0, 0), width=3)
    pen.line((a, b), fill=PARTIAL, width=1)
    pen.ellipse((b[0] - 2, b[1] - 2, b[0] + 2, b[1] + 2), fill=PARTIAL, outline=(0, 0, 0))


def _band(pen: ImageDraw.ImageDraw, pic: Image.Image, line: str, size: int, top: bool) -> None:
    pad = 3
    h = text.height(size) + 2 * pad
    y0 = 0 if top else pic.height - h
    pen.rectangle((0, y0, pic.width, y0 + h), fill=(0, 0, 0))
    text.draw_text(pen, (pad, y0 + pad), text.fit(line, size, pic.width - 2 * pad),
                   (255, 255, 255), size)


def silhouette(cam: Camera, o: Outline) -> list[tuple[float, float]]:
    """The projected outline of a cylinder: the convex hull of its two rims' images.

    Args:
        cam: The (scaled) camera.
        o: The cylinder.

    Returns:
        Polygon vertices in pixels (empty when the cylinder is behind the camera).
    """
    return silhouettes(cam, [o])[0]


def silhouettes(cam: Camera, outlines: list[Outline]) -> list[list[tuple[float, float]]]:
    """:func:`silhouette` of many cylinders at once (a frame's truth and markers together).

    The hull is read off the support function: for each of ``DIRECTIONS`` directions, the rim
    point furthest along it is a hull vertex, so one batched product and an argmax replace a
    Python hull per cylinder. A vertex whose corner is sharper than the directions' spacing
    can be skipped; the polygon then cuts a sliver of it.

    Args:
        cam: The (scaled) camera.
        outlines: The cylinders.

    Returns:
        One polygon per outline (empty when it is behind the camera or not a number).
    """
    if not outlines:
        return []
    rows = []
    for o in outlines:
        try:
            rows.append([*map(float, o.center), *map(float, o.axis), float(o.radius),
                         float(o.height)])
        except (TypeError, ValueError):
            rows.append([math.nan] * 8)
        if len(rows[-1]) != 8:
            rows[-1] = [math.nan] * 8
    p = np.array(rows, np.float64)
    c, a, radius, height = p[:, :3], p[:, 3:6], p[:, 6], p[:, 7]
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.sqrt((a * a).sum(axis=1))
        good = (n > 1e-9) & np.isfinite(n)
        a = np.where(good[:, None], a / np.where(good, n, 1.0)[:, None], [0.0, 1.0, 0.0])
        ref = np.where((np.abs(a[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
        e1 = _cross(a, ref)
        e1 /= np.sqrt((e1 * e1).sum(axis=1))[:, None]
        e2 = _cross(a, e1)
        rim = radius[:, None, None] * (_COS[None] * e1[:, None] + _SIN[None] * e2[:, None])
        half = 0.5 * np.where(np.isfinite(height), np.clip(height, MIN_H, MAX_H), MIN_H)
        ends = (c + a * half[:, None], c - a * half[:, None])
        pts = np.concatenate([ends[0][:, None] + rim, ends[1][:, None] + rim], axis=1)
        u, v, ok = cam.project(pts.reshape(-1, 3))
        uv = np.stack([u, v], axis=-1).reshape(len(outlines), -1, 2)
        best = np.argmax(uv @ _DIRECTIONS, axis=1)
    ok = ok.reshape(len(outlines), -1).all(axis=1)
    out = []
    for i in range(len(outlines)):
        if not ok[i]:
            out.append([])
            continue
        xy = uv[i].tolist()
        out.append([tuple(xy[j]) for j in dict.fromkeys(best[i].tolist())])
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # Row-wise cross products of (n, 3) arrays: np.cross's axis handling costs more than this.
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)
