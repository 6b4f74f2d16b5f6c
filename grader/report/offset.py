"""A systematic offset of the matched cylinder centres (toward the camera, along x or z), said once."""

from __future__ import annotations

from typing import Any

import numpy as np

from grader.checks.cylinders import DEFAULTS

OFFSET = float(DEFAULTS["bias_offset"])  # a centre this far off in one direction counts
FRACTION = float(DEFAULTS["bias_fraction"])  # ... in at least this share of the matches
MIN_MATCHES = 3
DIRECTIONS = (("toward_camera", 1.0, "toward the camera"),
              ("toward_camera", -1.0, "away from the camera"),
              ("dx", 1.0, "to the right (+x)"), ("dx", -1.0, "to the left (−x)"),
              ("dz", 1.0, "farther (+z)"), ("dz", -1.0, "nearer (−z)"))


def offset_view(details: dict[str, Any]) -> list[dict[str, Any]]:
    """Each direction most matched centres are off in, with the frames it holds on.

    A direction is said when at least ``FRACTION`` of the matches (and ``MIN_MATCHES``) sit
    ``OFFSET`` or more that way: toward or away from the camera, or along x or z. Along z is
    left out when it is the camera's direction already said (a camera looking along z).

    Args:
        details: The cylinder check's details (its ``errors`` rows: ``recording``, ``frame``,
            ``toward_camera``, ``dx``, ``dz``, ``weight``).

    Returns:
        ``[{"direction", "median_cm", "matches", "of", "frames": [{"recording", "frame",
        "anchor"}], "text"}]``, empty when the offsets scatter.
    """
    from grader.pictures.frames import anchor

    rows = [r for r in details.get("errors") or [] if isinstance(r, dict)]
    out: list[dict[str, Any]] = []
    if len(rows) < MIN_MATCHES:
        return out
    said_camera = False
    for key, sign, words in DIRECTIONS:
        vals = np.array([float(r.get(key)) if isinstance(r.get(key), (int, float)) else np.nan
                         for r in rows]) * sign
        hold = np.nan_to_num(vals, nan=-np.inf) >= OFFSET
        if hold.sum() < MIN_MATCHES or hold.mean() < FRACTION:
            continue
        if key == "dz" and said_camera:
            continue  # the camera looks along z: nearer is toward it, said once
        said_camera = said_camera or key == "toward_camera"
        frames = sorted({(str(r.get("recording")), int(r.get("frame") or 0))
                         for r, h in zip(rows, hold, strict=True) if h})
        med = float(np.median(vals[hold])) * 100
        out.append({
            "direction": words, "median_cm": round(med, 1), "matches": int(hold.sum()),
            "of": len(rows),
            "frames": [{"recording": rec, "frame": f, "anchor": anchor(rec, f)}
                       for rec, f in frames],
            "text": (f"Your centres sit a median {med:.1f} cm {words} in {int(hold.sum())} of "
                     f"{len(rows)} matches, on {len(frames)} frame(s)"),
        })
    return out
