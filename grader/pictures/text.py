"""Text on pictures from cached glyphs: FreeType rasterizes each character once, not per label."""

from __future__ import annotations

import functools

import numpy as np
from PIL import Image, ImageDraw, ImageFont

Font = ImageFont.ImageFont | ImageFont.FreeTypeFont


@functools.lru_cache(maxsize=8)
def font(size: int) -> Font:
    """Pillow's own bundled font at ``size`` pixels: the same glyphs on every machine."""
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has only the bitmap font
        return ImageFont.load_default()


@functools.lru_cache(maxsize=8)
def _line(size: int) -> tuple[int, int]:
    # The rows a glyph cell spans, from the text box's top: accents above it and descenders
    # below keep their pixels.
    f = font(size)
    top = min(0, int(f.getbbox("ÅÉÎ")[1]))
    return top, max(int(f.getbbox("Agjy|")[3]), sum(f.getmetrics())) - top


@functools.lru_cache(maxsize=2048)
def _glyph(size: int, ch: str) -> tuple[np.ndarray, int, int]:
    """A character as a cell of the line's height: ``(cell, spill_left, advance)``.

    Pillow renders a string by rasterizing every glyph again (~40 us each, most of a label's
    cost); its basic layout places glyphs at whole-pixel advances without kerning, so cells
    rendered once and laid side by side give the very pixels of the string. A cell is the
    advance wide plus what the glyph spills past it on either side (rarely a pixel).
    """
    f = font(size)
    top, height = _line(size)
    mask, (ox, oy) = f.getmask2(ch, "L")
    m = np.asarray(mask, np.uint8).reshape(mask.size[1], mask.size[0])
    adv = int(round(f.getlength(ch)))
    left = max(0, -ox)
    cell = np.zeros((height, left + max(adv, ox + m.shape[1])), np.uint8)
    y0 = oy - top
    rows = slice(max(0, y0), min(height, y0 + m.shape[0]))
    cell[rows, left + ox:left + ox + m.shape[1]] = m[rows.start - y0:rows.stop - y0]
    return cell, left, adv


def one_line(text: str) -> str:
    """The text with line breaks and tabs as spaces: a label or band is a single line."""
    return " ".join(text.split())


def width(text: str, size: int) -> int:
    """The advance width of ``text`` (one line) in pixels."""
    return sum(_glyph(size, ch)[2] for ch in text)


def height(size: int) -> int:
    """The height of a line, from the top of the text box to below the descenders."""
    return int(font(size).getbbox("Ag")[3])


def fit(text: str, size: int, limit: float) -> str:
    """The text, cut with an ellipsis to fit ``limit`` pixels.

    Args:
        text: The text.
        size: Font size.
        limit: Width available.

    Returns:
        ``text`` if it fits, else its longest prefix (trailing spaces dropped) plus "…" that does.
    """
    if width(text, size) <= limit:
        return text
    room = limit - width("…", size)
    used = 0
    cut = 0
    for i, ch in enumerate(text):
        used += _glyph(size, ch)[2]
        if used > room:
            break
        cut = i + 1
    return text[:cut].rstrip() + "…"


def draw_text(pen: ImageDraw.ImageDraw, xy: tuple[float, float], text: str,
              rgb: tuple[int, int, int], size: int) -> None:
    """Draw one line of text with its box's top-left corner at ``xy``, like ``pen.text``.

    Args:
        pen: The drawing context.
        xy: Top-left corner of the text box (fractions dropped).
        text: One line.
        rgb: Ink colour.
        size: Font size.
    """
    if text:
        mask, dx, dy = _rendered(text, size)
        pen.bitmap((int(xy[0]) + dx, int(xy[1]) + dy), mask, fill=rgb)


@functools.lru_cache(maxsize=512)
def _rendered(text: str, size: int) -> tuple[Image.Image, int, int]:
    # Labels repeat from frame to frame ("red", "you: red"): each is composed once.
    glyphs = [_glyph(size, ch) for ch in text]
    top = _line(size)[0]
    pad = max(g[1] for g in glyphs)  # room for the first glyph's left spill
    rows = glyphs[0][0].shape[0]
    # The advance-wide middles side by side in one call, then the few spills added on top.
    canvas = np.hstack([np.zeros((rows, pad), np.uint8)]
                       + [c[:, left:left + adv] for c, left, adv in glyphs]
                       + [np.zeros((rows, max(c.shape[1] for c, *_ in glyphs)), np.uint8)])
    x = pad
    for c, left, adv in glyphs:
        # Spills are laid over their neighbours as FreeType's renderer does ("over": a + b - ab).
        for lo, hi in ((0, left), (left + adv, c.shape[1])):
            if hi > lo:
                region = canvas[:, x - left + lo:x - left + hi]
                src = c[:, lo:hi].astype(np.uint32)
                tmp = region.astype(np.uint32) * (255 - src) + 128
                region[...] = src + (((tmp >> 8) + tmp) >> 8)
        x += adv
    return Image.fromarray(canvas, "L"), -pad, top
