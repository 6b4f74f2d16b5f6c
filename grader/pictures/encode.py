"""Encode a picture compactly and deterministically, for embedding in a self-contained page."""

from __future__ import annotations

import base64
import io

from PIL import Image

QUALITY = 72  # photos of a scene: artefacts are invisible at this size, and a frame is ~25 kB


def jpeg(pic: Image.Image, quality: int = QUALITY) -> bytes:
    """JPEG bytes of a picture; the same picture always gives the same bytes.

    Args:
        pic: An RGB image.
        quality: The JPEG quality.

    Returns:
        Baseline JPEG with fixed settings and no metadata (no EXIF, no timestamp).
    """
    buf = io.BytesIO()
    pic.convert("RGB").save(buf, "JPEG", quality=quality, optimize=False, progressive=False,
                            subsampling="4:2:0")
    return buf.getvalue()


def data_uri(data: bytes, mime: str = "image/jpeg") -> str:
    """A ``data:`` URI of encoded image bytes, for an ``<img src>`` in a single-file page."""
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")
