"""Reading what a student's find_plane_ransac, find_single_cylinder and rgb_to_hsv return.

The skeleton leaves the return values open, so every common shape is read rather than one
being required: a plane as ``(normal, d, mask)``, ``(model, mask)``, ``(points_without_floor,
mask)``, a bare mask, indices, a dict or ``None``; a cylinder as ``(center, axis, radius,
mask)``, ``(found, mask, axis)``, ``None``, ...; HSV in degrees, [0, 1] or OpenCV's [0, 180].
Each reader says how it read the value, so the report can tell the student.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_MASK_KEYS = ("mask", "inliers", "inlier_mask", "inlier_idx", "inlier_indices", "indices", "idx")
_NORMAL_KEYS = ("normal", "n", "plane_normal")
_D_KEYS = ("d", "offset", "dist", "distance")
_MODEL_KEYS = ("model", "plane", "coeffs", "coefficients", "plane_model", "abcd")
_POINT_KEYS = ("points", "pts", "remaining", "rest", "outliers", "points_without_floor", "cloud")
_CENTER_KEYS = ("center", "centre", "c", "position", "point")
_AXIS_KEYS = ("axis", "direction", "dir")
_RADIUS_KEYS = ("radius", "r")
_FOUND_KEYS = ("found", "ok", "success", "valid")


def probe_seed(ctx: Any, params: dict[str, Any]) -> int:
    """The seed the probes were built with: ``params["seed"]``, else the context's rubric seed."""
    return int(params.get("seed", getattr(ctx, "seed", 0)))


def pick_probe(probes: dict[str, Any], name: str) -> Any:
    """The probe result to read: ``name`` if it ran, else ``name_module``, else whichever exists."""
    options = [probes.get(name), probes.get(name + "_module")]
    for pr in options:
        if pr is not None and pr.ok:
            return pr
    return next((pr for pr in options if pr is not None), None)


@dataclass
class Part:
    """One element of a return value, classified."""

    kind: str  # none, flag, scalar, mask, indices, vec3, vec4, points, object, unknown
    value: Any
    key: str | None = None


def _is_object(v: Any) -> bool:
    return isinstance(v, dict) and "__object__" in v


def _is_number(x: Any) -> bool:
    """A Python or NumPy number, or a 0-d numeric array (``np.float32(1)``, ``np.array(1.0)``)."""
    if isinstance(x, (bool, int, float, np.number, np.bool_)):
        return True
    return isinstance(x, np.ndarray) and x.ndim == 0 and x.dtype.kind in "biuf"


def _as_array(v: Any) -> np.ndarray | None:
    if isinstance(v, np.ndarray):
        return v
    if isinstance(v, (list, tuple)) and v and all(_is_number(x) for x in v):
        # 0-d arrays among the numbers (``(np.array(0.), np.array(1.), ...)``) are numbers too.
        return np.asarray([x.item() if isinstance(x, np.ndarray) else x for x in v])
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) for x in v):
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            return None
        return arr if arr.ndim == 2 else None
    return None


def classify(v: Any, n: int, key: str | None = None) -> Part:
    """Classify one element of a return value, knowing the input had ``n`` points."""
    if v is None:
        return Part("none", None, key)
    if isinstance(v, (bool, np.bool_)):
        return Part("flag", bool(v), key)
    if isinstance(v, (int, float, np.number)):
        return Part("scalar", float(v), key)
    if _is_object(v):
        return Part("object", v, key)
    arr = _as_array(v)
    if arr is None:
        return Part("unknown", v, key)
    if arr.ndim == 0:
        return classify(arr.item(), n, key) if arr.dtype.kind in "biuf" else Part("unknown", v, key)
    if arr.dtype == bool and arr.ndim == 1 and len(arr) == n:
        return Part("mask", arr, key)
    if arr.ndim == 1 and np.issubdtype(arr.dtype, np.integer):
        if len(arr) == n and set(np.unique(arr).tolist()) <= {0, 1} and n > 4:
            return Part("mask", arr.astype(bool), key)
        # Indices are unique; an int vector like [0, 1, 0] is a normal, not an index list.
        if len(arr) == 0 or (arr.min() >= 0 and arr.max() < n and len(np.unique(arr)) == len(arr)):
            return Part("indices", arr.astype(np.int64), key)
    if arr.ndim == 1 and len(arr) == 1 and n > 1 and arr.dtype.kind in "biuf":
        # A one-element array where a number was meant (``d = -normal @ p`` of a (1, 3) p).
        return classify(arr[0].item(), n, key)
    if arr.ndim == 1 and len(arr) == 3:
        return Part("vec3", arr.astype(float), key)
    if arr.ndim == 1 and len(arr) == 4:
        return Part("vec4", arr.astype(float), key)
    if arr.ndim == 1 and len(arr) == n and n > 4:
        vals = np.unique(arr)
        if np.isin(vals, (0.0, 1.0)).all():
            return Part("mask", arr.astype(bool), key)
    if arr.ndim == 1 and len(arr) == 7:
        return Part("vec7", arr.astype(float), key)
    if arr.ndim == 2 and arr.shape[1] >= 3 and len(arr) > 0:
        return Part("points", arr[:, :3].astype(float), key)
    if arr.ndim == 2 and len(arr) == 0:
        return Part("points", np.zeros((0, 3)), key)
    return Part("unknown", v, key)


def flatten(value: Any, n: int) -> list[Part]:
    """Split a return value into classified parts.

    A tuple or list that is itself one thing (a mask, an index list, a vector, points) is one
    part; otherwise its elements are opened, recursively (``((normal, d), mask)``).
    """
    if isinstance(value, dict) and not _is_object(value):
        parts: list[Part] = []
        for k, v in value.items():
            sub = flatten(v, n) if isinstance(v, (tuple, list, dict)) else [classify(v, n)]
            if len(sub) == 1:
                sub[0].key = str(k).lower()
            parts.extend(sub)
        return parts
    if isinstance(value, (tuple, list)):
        whole = classify(value, n)
        if whole.kind != "unknown":
            return [whole]
        parts = []
        for v in value:
            parts.extend(flatten(v, n))
        return parts
    return [classify(value, n)]


def _fit_plane(pts: np.ndarray) -> tuple[np.ndarray, float] | None:
    if len(pts) < 3:
        return None
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    nrm = vt[-1]
    return nrm, float(-nrm @ c)


def _rows_in(sub: np.ndarray, pts: np.ndarray, tol: float = 1e-4) -> np.ndarray:
    """Mask of ``pts`` rows that appear in ``sub`` (a student's returned subset of the input)."""
    from scipy.spatial import cKDTree

    mask = np.zeros(len(pts), dtype=bool)
    sub = sub[np.isfinite(sub).all(axis=1)]
    if len(sub) == 0:
        return mask
    dist, idx = cKDTree(pts).query(sub, k=1)
    mask[idx[dist <= tol]] = True
    return mask


def _orient_mask(
    mask: np.ndarray, truth_inliers: np.ndarray | None, what: str, notes: list[str]
) -> np.ndarray:
    """Decide whether a mask selects the plane's points or the points kept; return inliers."""
    if truth_inliers is None or not mask.any() or mask.all():
        return mask
    direct = np.sum(mask & truth_inliers) / max(np.sum(mask | truth_inliers), 1)
    flipped = np.sum(~mask & truth_inliers) / max(np.sum(~mask | truth_inliers), 1)
    if flipped > direct:
        notes.append(f"the {what} selects the points kept (not the plane): read inverted")
        return ~mask
    return mask


@dataclass
class PlaneReading:
    """A plane probe's return value, read."""

    convention: str
    readable: bool
    found: bool | None = None
    normal: np.ndarray | None = None
    d: float | None = None
    inliers: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)

    def against(
        self, normal: np.ndarray, d: float, truth_inliers: np.ndarray | None = None
    ) -> dict[str, Any]:
        """Compare with the true plane: angle (degrees, sign-free), offset, inlier overlap."""
        out: dict[str, Any] = {
            "convention": self.convention,
            "readable": self.readable,
            "found": self.found,
        }
        if self.notes:
            out["notes"] = list(self.notes)
        if (
            self.normal is not None
            and np.all(np.isfinite(self.normal))
            and np.linalg.norm(self.normal) > 0
        ):
            nrm = self.normal / np.linalg.norm(self.normal)
            dd = None if self.d is None else self.d / np.linalg.norm(self.normal)
            t = np.asarray(normal, dtype=float)
            t = t / np.linalg.norm(t)
            dot = float(nrm @ t)
            if dot < 0:
                nrm, dd = -nrm, (None if dd is None else -dd)
            out["normal"] = [round(float(x), 4) for x in nrm]
            out["angle_error_deg"] = round(math.degrees(math.acos(min(1.0, abs(dot)))), 3)
            if dd is not None and math.isfinite(dd):
                out["d"] = round(float(dd), 4)
                out["d_error"] = round(abs(float(dd) - float(d)), 4)
        if self.inliers is not None and truth_inliers is not None:
            tp = int(np.sum(self.inliers & truth_inliers))
            out["inliers"] = int(self.inliers.sum())
            out["inlier_precision"] = round(tp / max(int(self.inliers.sum()), 1), 4)
            out["inlier_recall"] = round(tp / max(int(truth_inliers.sum()), 1), 4)
        return out


def _pick(parts: list[Part], kinds: tuple[str, ...], keys: tuple[str, ...]) -> Part | None:
    for p in parts:
        if p.key in keys and p.kind in kinds:
            return p
    for p in parts:
        if p.key is None and p.kind in kinds:
            return p
    return None


def read_plane_return(
    value: Any, pts: np.ndarray, truth_inliers: np.ndarray | None = None
) -> PlaneReading:
    """Read a ``find_plane_ransac`` return value.

    Args:
        value: The decoded return value.
        pts: The (N, 3) points the method was given.
        truth_inliers: Which of them are on the dominant (floor) plane, to tell a mask of plane
            points from a mask of points kept.

    Returns:
        The reading; ``readable`` is False when nothing in it could be understood.
    """
    pts = np.asarray(pts, dtype=float)
    n = len(pts)
    if value is None:
        return PlaneReading("None (no plane found)", True, found=False)
    parts = flatten(value, n)
    kinds = [p.kind for p in parts]
    if all(k in ("none", "flag") for k in kinds):
        # (False, None), (None, None): the method says it found nothing.
        return PlaneReading("no plane (" + ", ".join(kinds) + ")", True, found=False)
    notes: list[str] = []
    normal, d, names = _plane_model(parts, kinds)
    inliers = _plane_inliers(parts, pts, truth_inliers, names, notes)
    found = None
    flag = _pick(parts, ("flag",), _FOUND_KEYS)
    if flag is not None:
        found = bool(flag.value)
        names.insert(0, "found")
    if normal is None and inliers is not None and inliers.sum() >= 3:
        fit = _fit_plane(pts[inliers])
        if fit is not None:
            normal, d = fit
            notes.append("the plane was fitted to the returned inliers (no model in the return)")
    readable = normal is not None or inliers is not None
    if found is None:
        found = readable
    if len(parts) > 1 or isinstance(value, (tuple, dict)):
        conv = "(" + ", ".join(names) + ")"
    else:
        conv = "bare " + (names[0] if names else kinds[0])
    if isinstance(value, dict):
        conv = "dict " + conv
    if not readable:
        conv = "unreadable: " + ", ".join(kinds)
    return PlaneReading(conv, readable, found, normal, d, inliers, notes)


def _plane_model(parts: list[Part], kinds: list[str]) -> tuple[Any, Any, list[str]]:
    """The plane's normal and offset in a return's parts, and the names of the parts read."""
    names: list[str] = []
    normal = d = None
    p4 = _pick(parts, ("vec4",), _MODEL_KEYS)
    p3 = _pick(parts, ("vec3",), _NORMAL_KEYS)
    pd = _pick(parts, ("scalar",), _D_KEYS)
    scalars = [p for p in parts if p.kind == "scalar"]
    if p4 is not None:
        normal, d = p4.value[:3], float(p4.value[3])
        names.append("model(4,)")
    elif p3 is not None:
        normal = p3.value
        names.append("normal")
        if pd is not None:
            d = pd.value
            names.append("d")
    elif len(scalars) >= 4 and not any(k in ("mask", "indices", "points") for k in kinds[:4]):
        normal = np.array([s.value for s in scalars[:3]])
        d = scalars[3].value
        names.append("a, b, c, d")
    return normal, d, names


def _plane_inliers(parts: list[Part], pts: np.ndarray, truth_inliers: np.ndarray | None,
                   names: list[str], notes: list[str]) -> np.ndarray | None:
    """Which points a return's mask, index list or points say are on the plane (oriented by
    the truth: a mask of points kept is turned round); names the parts read."""
    n = len(pts)
    inliers = None
    pm = _pick(parts, ("mask",), _MASK_KEYS)
    pi = _pick(parts, ("indices",), _MASK_KEYS)
    pp = _pick(parts, ("points",), _POINT_KEYS)
    if pm is not None:
        inliers = _orient_mask(pm.value, truth_inliers, "mask", notes)
        names.append("mask")
    elif pi is not None:
        m = np.zeros(n, dtype=bool)
        m[pi.value] = True
        inliers = _orient_mask(m, truth_inliers, "index list", notes)
        names.append("indices")
    if pp is not None:
        rows = _rows_in(pp.value, pts)
        if inliers is None:
            inliers = _orient_mask(rows, truth_inliers, "returned points", notes)
        kept = (
            inliers is not None and rows.sum() and np.sum(rows & ~inliers) >= np.sum(rows & inliers)
        )
        names.insert(0, "points_without_plane" if kept else "plane_points")
    return inliers


@dataclass
class CylinderReading:
    """A cylinder probe's return value, read."""

    convention: str
    readable: bool
    found: bool | None = None
    center: np.ndarray | None = None
    axis: np.ndarray | None = None
    radius: float | None = None
    inliers: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)

    def against(self, center: np.ndarray, radius: float) -> dict[str, Any]:
        """Compare with the true cylinder: x-z centre error, radius error, axis tilt."""
        out: dict[str, Any] = {
            "convention": self.convention,
            "readable": self.readable,
            "found": self.found,
        }
        if self.notes:
            out["notes"] = list(self.notes)
        if self.center is not None and np.all(np.isfinite(self.center)):
            out["center"] = [round(float(x), 4) for x in self.center]
            out["center_error_xz"] = round(
                float(math.hypot(self.center[0] - center[0], self.center[2] - center[2])), 4
            )
        if self.radius is not None and math.isfinite(self.radius):
            out["radius"] = round(float(self.radius), 4)
            out["radius_error"] = round(float(self.radius - radius), 4)
        if self.axis is not None and np.linalg.norm(self.axis) > 0:
            a = self.axis / np.linalg.norm(self.axis)
            out["axis_tilt_deg"] = round(math.degrees(math.acos(min(1.0, abs(float(a[1]))))), 3)
        return out


def _fit_circle_xz(pts: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Algebraic (Kasa) circle fit of points projected on x-z: centre (x, 0, z), radius."""
    if len(pts) < 3:
        return None
    x, z = pts[:, 0], pts[:, 2]
    a = np.column_stack([x, z, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, x * x + z * z, rcond=None)
    cx, cz = sol[0] / 2, sol[1] / 2
    r2 = sol[2] + cx * cx + cz * cz
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return np.array([cx, float(np.mean(pts[:, 1])), cz]), float(math.sqrt(r2))


def read_cylinder_return(value: Any, pts: np.ndarray) -> CylinderReading:
    """Read a ``find_single_cylinder`` return value.

    Args:
        value: The decoded return value.
        pts: The (N, 3) points the method was given.

    Returns:
        The reading; a centre missing from the return is fitted to the returned inliers.
    """
    pts = np.asarray(pts, dtype=float)
    n = len(pts)
    if value is None:
        return CylinderReading("None (no cylinder found)", True, found=False)
    parts = flatten(value, n)
    kinds = [p.kind for p in parts]
    names: list[str] = []
    notes: list[str] = []
    found = None
    flag = _pick(parts, ("flag",), _FOUND_KEYS)
    if flag is not None:
        found = bool(flag.value)
        names.append("found")
    center, axis, radius = _cylinder_model(parts, names)
    inliers = _cylinder_inliers(parts, pts, names)
    if center is None and inliers is not None and inliers.sum() >= 3:
        fit = _fit_circle_xz(pts[inliers])
        if fit is not None:
            center = fit[0]
            if radius is None:
                radius = fit[1]
                notes.append("radius fitted to the returned inliers")
            notes.append("centre fitted to the returned inliers (no centre in the return)")
    readable = center is not None or inliers is not None
    if found is None:
        found = readable and (inliers is None or bool(inliers.any()))
    elif found is False:
        readable = True
    conv = "(" + ", ".join(names) + ")" if names else "unreadable: " + ", ".join(kinds)
    if isinstance(value, dict):
        conv = "dict " + conv
    return CylinderReading(conv, readable, found, center, axis, radius, inliers, notes)


def _cylinder_model(parts: list[Part], names: list[str]) -> tuple[Any, Any, Any]:
    """The centre, axis and radius in a cylinder return's parts; names the parts read."""
    center = axis = radius = None
    vec7 = _pick(parts, ("vec7",), ("model",))
    vec3s = [p for p in parts if p.kind == "vec3"]
    keyed_c = (
        _pick(vec3s, ("vec3",), _CENTER_KEYS) if any(p.key in _CENTER_KEYS for p in vec3s) else None
    )
    keyed_a = (
        _pick(vec3s, ("vec3",), _AXIS_KEYS) if any(p.key in _AXIS_KEYS for p in vec3s) else None
    )
    if vec7 is not None:
        center, axis, radius = vec7.value[:3], vec7.value[3:6], float(vec7.value[6])
        names.append("model(7,)")
    if keyed_c is not None or keyed_a is not None:
        center = keyed_c.value if keyed_c is not None else None
        axis = keyed_a.value if keyed_a is not None else None
    elif len(vec3s) >= 2:
        axis, center = _axis_and_center(vec3s, names)
    elif len(vec3s) == 1:
        v = vec3s[0].value
        nv = float(np.linalg.norm(v))
        if abs(nv - 1.0) < 0.05 and abs(v[1]) / max(nv, 1e-9) > 0.7:
            axis = v
            names.append("axis")
        else:
            center = v
            names.append("center")
    if keyed_c is not None:
        names.append("center")
    if keyed_a is not None:
        names.append("axis")
    scalars = [p for p in parts if p.kind == "scalar"]
    pr = _pick(scalars, ("scalar",), _RADIUS_KEYS)
    if radius is None and pr is not None:
        radius = pr.value
        names.append("radius")
    return center, axis, radius


def _axis_and_center(vec3s: list[Part], names: list[str]) -> tuple[Any, Any]:
    """Of two unnamed vectors, which is the axis: the unit-length, near-vertical one."""
    def axis_score(v: np.ndarray) -> float:
        nv = float(np.linalg.norm(v))
        return abs(nv - 1.0) + (1.0 - abs(v[1]) / max(nv, 1e-9))

    a_i = min(range(2), key=lambda i: axis_score(vec3s[i].value))
    names.extend(["center", "axis"] if a_i == 1 else ["axis", "center"])
    return vec3s[a_i].value, vec3s[1 - a_i].value


def _cylinder_inliers(parts: list[Part], pts: np.ndarray, names: list[str]) -> np.ndarray | None:
    """The points a cylinder return's mask, index list or inlier points name."""
    pm = _pick(parts, ("mask",), _MASK_KEYS)
    pi = _pick(parts, ("indices",), _MASK_KEYS)
    pp = _pick(parts, ("points",), ("inliers", "points", "pts"))
    if pm is not None:
        names.append("mask")
        return pm.value
    if pi is not None:
        inliers = np.zeros(len(pts), dtype=bool)
        inliers[pi.value] = True
        names.append("indices")
        return inliers
    if pp is not None:
        names.append("inlier_points")
        return _rows_in(pp.value, pts)
    return None


# ----------------------------------------------------------------------------- HSV


def hsv_triples(value: Any, n: int | None = None) -> np.ndarray | None:
    """Turn the results of an rgb_to_hsv probe into an (N, 3) float array, or None.

    Accepts a list of per-call results (each a tuple/list/array of 3 or a dict with h, s, v),
    an (N, 3) or (3, N) array, or a tuple of three (N,) arrays.

    Args:
        value: The decoded value.
        n: The number of colours sent, to orient a (3, N) array.

    Returns:
        The triples; rows that could not be read are NaN.
    """
    if isinstance(value, dict) and not _is_object(value):
        keys = {str(k).lower()[:1]: v for k, v in value.items()}
        if {"h", "s", "v"} <= set(keys):
            value = (keys["h"], keys["s"], keys["v"])
    if isinstance(value, tuple) and len(value) == 3:
        try:
            cols = [np.asarray(c, dtype=float).reshape(-1) for c in value]
        except (TypeError, ValueError):
            cols = None
        if (
            cols is not None
            and len({len(c) for c in cols}) == 1
            and (n is None or len(cols[0]) == n)
            and len(cols[0]) > 1
        ):
            return np.column_stack(cols)
    if isinstance(value, np.ndarray):
        arr = value.astype(float) if value.dtype != object else None
        if arr is None:
            return None
        if arr.ndim == 2 and arr.shape[1] == 3 and (n is None or arr.shape[0] == n):
            return arr
        if arr.ndim == 2 and arr.shape[0] == 3 and (n is None or arr.shape[1] == n):
            return arr.T.copy()
        if arr.ndim == 3 and arr.shape[-1] == 3:
            return arr.reshape(-1, 3)
        return None
    if isinstance(value, list):
        out = np.full((len(value), 3), np.nan)
        for i, v in enumerate(value):
            if isinstance(v, dict) and not _is_object(v):
                ks = {str(k).lower()[:1]: x for k, x in v.items()}
                v = [ks.get("h"), ks.get("s"), ks.get("v")]
            try:
                row = np.asarray(v, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                continue
            if len(row) == 3:
                out[i] = row
        return out
    return None


# Hue scale (multiply to get degrees), S/V scale (divide to get [0, 1]), and what to call it.
HSV_CONVENTIONS = (
    ("degrees, S and V in [0, 1] (the skeleton's)", 1.0, 1.0, False),
    ("H in [0, 1] (scaled by 360), S and V in [0, 1]", 360.0, 1.0, False),
    ("H in [0, 180] (OpenCV style, doubled), S and V in [0, 1]", 2.0, 1.0, True),
    ("H in degrees, S and V in [0, 255]", 1.0, 255.0, False),
    ("H in [0, 1] (scaled by 360), S and V in [0, 255]", 360.0, 255.0, False),
    ("H in [0, 180] (OpenCV style, doubled), S and V in [0, 255] (OpenCV 8-bit)", 2.0, 255.0, True),
    ("H in radians (scaled by 180/π), S and V in [0, 1]", 180.0 / math.pi, 1.0, False),
    ("H in degrees, S and V in percent", 1.0, 100.0, False),
)


@dataclass
class HsvAgreement:
    """How well a student's HSV values agree with colorsys under one reading."""

    convention: str
    fraction: float
    agree: np.ndarray  # bool per sample
    hue_err: np.ndarray  # degrees, NaN where hue is free
    s_err: np.ndarray
    v_err: np.ndarray
    hue_tol: float
    sv_tol: float


def hsv_agreement(
    student: np.ndarray, truth: np.ndarray, hue_tol: float, sv_tol: float
) -> list[HsvAgreement]:
    """Score every HSV reading of the student's values; the best first.

    Args:
        student: (N, 3) as returned.
        truth: (N, 3) colorsys values: H degrees, S and V in [0, 1].
        hue_tol: Degrees.
        sv_tol: In [0, 1] units.

    Returns:
        One agreement per convention, best (most agreeing, then the skeleton's order) first.
    """
    out = []
    grey = truth[:, 1] <= 1e-12
    black = truth[:, 2] <= 1e-12
    for name, hscale, svscale, quantized in HSV_CONVENTIONS:
        h = student[:, 0] * hscale
        s = student[:, 1] / svscale
        v = student[:, 2] / svscale
        ht, st = hue_tol, sv_tol
        if quantized:
            # OpenCV's 8-bit output is rounded to 2° of hue and 1/255 of S and V: rounding is
            # the convention's, not an error.
            ht = hue_tol + 1.0
        if svscale == 255.0:
            st = sv_tol + 0.5 / 255.0
        dh = np.abs((h - truth[:, 0] + 180.0) % 360.0 - 180.0)
        dh = np.where(grey, np.nan, dh)
        ds = np.where(black, 0.0, np.abs(s - truth[:, 1]))
        dv = np.abs(v - truth[:, 2])
        with np.errstate(invalid="ignore"):
            ok = (grey | (dh <= ht)) & (ds <= st) & (dv <= st)
        # A grey's hue is free, even NaN; S and V must be numbers.
        ok &= np.isfinite(student[:, 1:]).all(axis=1) & (grey | np.isfinite(student[:, 0]))
        out.append(HsvAgreement(name, float(ok.mean()) if len(ok) else 0.0, ok, dh, ds, dv, ht, st))
    # Stable sort keeps the skeleton's convention first on a tie.
    return sorted(out, key=lambda a: -a.fraction)
