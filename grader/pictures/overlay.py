"""What is drawn on a frame's picture (tints, dots, cylinder outlines, a reason) and the drawing."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from grader.pictures.camera import Camera, colour_image, step_for
from grader.recordings.model import Cloud

# Named colours as the report's SVGs draw them, so a picture and a plot agree.
NAMED = {"red": (214, 39, 40), "green": (44, 160, 44), "blue": (31, 119, 180),
         "pink": (227, 119, 194)}
UNKNOWN = (200, 200, 200)
RING = 16  # points per rim circle of a cylinder silhouette
MIN_H, MAX_H = 0.02, 3.0  # a marker's height is clamped to this, so a 0 or 1e9 scale still draws


@dataclass
class Tint:
    """Input points shown in a colour: ``index`` holds their positions in the input cloud.

    Indices rather than a mask, so a caller can test only the pixels the picture keeps.
    """

    index: np.ndarray
    rgb: tuple[int, int, int]
    alpha: float = 0.55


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


@dataclass
class Overlay:
    """Everything drawn on one frame, bottom to top: tints, dots, outlines, then the reason."""

    tints: list[Tint] = field(default_factory=list)
    dots: list[Dots] = field(default_factory=list)
    outlines: list[Outline] = field(default_factory=list)
    reason: str = ""  # one line at the bottom (a failed frame's why)
    note: str = ""  # one line at the top (e.g. "no pixel grid: a virtual camera")


def colour_of(name: str | None) -> tuple[int, int, int]:
    """The drawing colour of a cylinder colour name (grey when unknown)."""
    return NAMED.get(name or "", UNKNOWN)


@functools.lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    # Pillow's own bundled font: the same glyphs on every machine, so the same bytes.
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has only the bitmap font
        return ImageFont.load_default()


def draw(cloud: Cloud, cam: Camera, overlay: Overlay, max_width: int = 640) -> Image.Image:
    """Draw a frame's picture.

    Args:
        cloud: The input cloud.
        cam: Its camera at full size (:func:`grader.pictures.camera.fit_camera`).
        overlay: What to draw on it.
        max_width: The picture's width limit; the image is downscaled by slicing.

    Returns:
        An RGB image.
    """
    step = step_for(cam, max_width)
    small = cam.scaled(step)
    img = colour_image(cloud, cam, step)
    for t in overlay.tints:
        _tint(img, cloud, cam, small, step, t)
    for d in overlay.dots:
        _dots(img, small, d)
    pic = Image.fromarray(img, "RGB")
    # A small cloud (the bundled 320x180) is enlarged by whole pixels, so lines and text are
    # drawn as crisply as on a full-resolution frame.
    up = max(1, max_width // pic.width)
    if up > 1:
        pic = pic.resize((pic.width * up, pic.height * up), Image.Resampling.NEAREST)
        small = Camera(small.fx * up, small.fy * up, (small.cx + 0.5) * up - 0.5,
                       (small.cy + 0.5) * up - 0.5, pic.width, pic.height, small.organized)
    font = _font(max(10, pic.width // 48))
    labels = []
    for o in overlay.outlines:
        poly = silhouette(small, o)
        if len(poly) < 3:
            continue
        xs = [p[0] for p in poly]
        ys = [p[1] for p in poly]
        _outline(pic, poly, o, (min(xs), min(ys), max(xs), max(ys)))
        if o.label:
            # The truth is labelled above its outline, the student's markers below theirs.
            labels.append((min(xs), max(ys) if o.fill else min(ys), o))
    pen = ImageDraw.Draw(pic)
    for x, y, o in labels:
        h = font.getbbox("Ag")[3]
        tw = font.getlength(o.label)
        x = max(1.0, min(x, pic.width - tw - 1))
        y = y + 2 if o.fill else y - h - 3
        y = max(1.0, min(y, pic.height - h - 1))
        # A dark chip under the label: as legible as a stroked outline at a quarter of the cost.
        pen.rectangle((x - 1, y, x + tw + 1, y + h + 1), fill=(0, 0, 0))
        pen.text((x, y), o.label, fill=o.rgb, font=font)
    for text, top in ((overlay.note, True), (overlay.reason, False)):
        if text:
            _band(pen, pic, text, font, top)
    return pic


def _outline(pic: Image.Image, poly: list[tuple[float, float]], o: Outline,
             bbox: tuple[float, float, float, float]) -> None:
    # Translucent ink is composited over the outline's own box only, not the whole picture.
    pad = o.width + 3
    x0, y0 = max(0, int(bbox[0]) - pad), max(0, int(bbox[1]) - pad)
    x1, y1 = min(pic.width, int(bbox[2]) + pad + 1), min(pic.height, int(bbox[3]) + pad + 1)
    if x1 <= x0 or y1 <= y0:
        return
    local = [(x - x0, y - y0) for x, y in poly]
    layer = Image.new("RGBA", (x1 - x0, y1 - y0), (0, 0, 0, 0))
    ink = ImageDraw.Draw(layer)
    if o.fill:
        ink.polygon(local, fill=(*o.rgb, 70), outline=(*o.rgb, 255), width=o.width)
    else:
        ink.polygon(local, outline=(0, 0, 0, 200), width=o.width + 2)
        ink.polygon(local, outline=(*o.rgb, 255), width=o.width)
    box = (x0, y0, x1, y1)
    pic.paste(Image.alpha_composite(pic.crop(box).convert("RGBA"), layer).convert("RGB"), box)


def _band(pen: ImageDraw.ImageDraw, pic: Image.Image, text: str, font, top: bool) -> None:
    pad = 3
    h = font.getbbox("Ag")[3] + 2 * pad
    y0 = 0 if top else pic.height - h
    pen.rectangle((0, y0, pic.width, y0 + h), fill=(0, 0, 0))
    pen.text((pad, y0 + pad), fit(text, font, pic.width - 2 * pad), fill=(255, 255, 255),
             font=font)


def fit(text: str, font, width: float) -> str:
    """The text, cut with an ellipsis to fit ``width`` pixels in ``font``."""
    if font.getlength(text) <= width:
        return text
    lo, hi = 0, len(text)  # the longest prefix that fits with its ellipsis, by bisection
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if font.getlength(text[:mid].rstrip() + "…") <= width:
            lo = mid
        else:
            hi = mid - 1
    return text[:lo].rstrip() + "…"


def _tint(img: np.ndarray, cloud: Cloud, cam: Camera, small: Camera, step: int, t: Tint) -> None:
    idx = np.asarray(t.index, np.int64).reshape(-1)
    if not len(idx):
        return
    h, w = img.shape[:2]
    if cam.organized:
        row, col = np.divmod(idx, cloud.width)
        flat = (row // step) * w + col // step
    else:
        u, v, ok = small.project(np.asarray(cloud.xyz)[idx])
        ui, vi, _ = _inside(u, v, ok, small)
        flat = vi * w + ui
    if len(flat) * 8 < h * w:
        # Few pixels: blend just those, in integer 1/256ths.
        a = int(round(t.alpha * 256))
        view = img.reshape(-1, 3)
        px = view[flat].astype(np.uint16)
        view[flat] = ((px * (256 - a) + np.asarray(t.rgb, np.uint16) * a) >> 8).astype(np.uint8)
        return
    # Many (the floor): Pillow blends and pastes under a mask in C, cheaper than NumPy's row
    # gathers and (N, 3) broadcasts.
    mask = np.zeros(h * w, np.uint8)
    mask[flat] = 255
    base = Image.fromarray(img, "RGB")
    tinted = Image.blend(base, Image.new("RGB", base.size, tuple(t.rgb)), float(t.alpha))
    base.paste(tinted, (0, 0), Image.fromarray(mask.reshape(h, w), "L"))
    img[...] = np.asarray(base)


def _inside(u: np.ndarray, v: np.ndarray, ok: np.ndarray, cam: Camera
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ui = np.round(np.where(ok, u, -1.0)).astype(np.int64)
    vi = np.round(np.where(ok, v, -1.0)).astype(np.int64)
    ok = ok & (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
    return ui[ok], vi[ok], ok


def _dots(img: np.ndarray, small: Camera, d: Dots) -> None:
    xyz = np.asarray(d.xyz).reshape(-1, 3)
    if not len(xyz):
        return
    u, v, ok = small.project(xyz)
    ui, vi, _ = _inside(u, v, ok, small)
    h, w = img.shape[:2]
    # A dark rim under a bright centre keeps a dot visible on any background.
    for du, dv, c in ((1, 0, (0, 0, 0)), (0, 1, (0, 0, 0)), (0, 0, d.rgb)):
        img[np.minimum(vi + dv, h - 1), np.minimum(ui + du, w - 1)] = c


def silhouette(cam: Camera, o: Outline) -> list[tuple[float, float]]:
    """The projected outline of a cylinder: the convex hull of its two rims' images.

    Args:
        cam: The (scaled) camera.
        o: The cylinder.

    Returns:
        Polygon vertices in pixels (empty when the cylinder is behind the camera).
    """
    a = np.asarray(o.axis, np.float64)
    n = float(np.linalg.norm(a))
    a = a / n if n > 1e-9 and math.isfinite(n) else np.array([0.0, 1.0, 0.0])
    e1 = _cross(a, np.array([1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 0.0, 1.0]))
    e1 /= math.sqrt(float(e1 @ e1))
    e2 = _cross(a, e1)
    th = np.linspace(0.0, 2 * math.pi, RING, endpoint=False)
    rim = o.radius * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    half = 0.5 * min(max(float(o.height), MIN_H), MAX_H) * a
    c = np.asarray(o.center, np.float64)
    pts = np.vstack([c + half + rim, c - half + rim])
    u, v, ok = cam.project(pts)
    if not ok.all():
        return []
    return _hull(list(zip(u.tolist(), v.tolist())))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross's generality costs more than the six products of two 3-vectors.
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    # Andrew's monotone chain: 32 points, so plain Python is cheaper than importing scipy.
    pts = sorted(set(points))
    if len(pts) < 3:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]
