"""The camera behind a cloud: pinhole intrinsics fitted from the cloud."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grader.pictures import PictureError
from grader.recordings.model import Cloud

FIT_SAMPLES = 4000  # grid points used for the least-squares fit: plenty for four numbers
MIN_FIT = 50  # fewer valid pixels than this and the grid tells nothing; treat as unorganized
VIRTUAL_WIDTH, VIRTUAL_HEIGHT = 640, 360  # the view drawn for a cloud with no pixel grid


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the optical frame (x right, y down, z forward), in pixels.

    ``organized`` says the intrinsics were fitted to the cloud's own pixel grid; otherwise
    they are a virtual camera chosen so the cloud fills the view (the picture says so).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    organized: bool

    def project(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates of camera-frame points.

        Args:
            xyz: (N, 3) points.

        Returns:
            ``(u, v, ok)``: float pixel columns and rows, and which points lie in front of
            the camera (z > 5 cm) with finite coordinates.
        """
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            ok = np.isfinite(p).all(axis=1) & (z > 0.05)
            zs = np.where(ok, z, 1.0)
            u = self.fx * p[:, 0] / zs + self.cx
            v = self.fy * p[:, 1] / zs + self.cy
        return u, v, ok

    def scaled(self, step: int) -> Camera:
        """The same camera seen through an image downscaled by taking every ``step``-th pixel."""
        # Pixel i of the sliced image is pixel i*step of the full one: centres map exactly.
        return Camera(self.fx / step, self.fy / step, self.cx / step, self.cy / step,
                      -(-self.width // step), -(-self.height // step), self.organized)


def is_organized(cloud: Cloud) -> bool:
    """Whether the cloud's points form a ``height`` × ``width`` pixel grid."""
    return cloud.height > 1 and cloud.width > 1 and cloud.height * cloud.width == len(cloud.xyz)


def fit_camera(cloud: Cloud) -> Camera:
    """Fit fx, fy, cx, cy to a cloud.

    An organized cloud's point at row v, column u is where the camera saw it, so
    ``u = fx·x/z + cx`` and ``v = fy·y/z + cy`` are fitted by least squares over a sample of its
    valid pixels. A cloud without a grid gets a virtual camera looking down +z whose focal
    length fits the points' angular spread into a 640×360 view.

    Args:
        cloud: A decoded cloud (optical frame).

    Returns:
        The camera.

    Raises:
        PictureError: The cloud has no point in front of the camera.
    """
    xyz = np.asarray(cloud.xyz, dtype=np.float32).reshape(-1, 3)
    if is_organized(cloud):
        cam = _fit_grid(xyz, cloud.width, cloud.height)
        if cam is not None:
            return cam
    return _virtual(xyz)


def _fit_grid(xyz: np.ndarray, width: int, height: int) -> Camera | None:
    n = len(xyz)
    step = max(1, n // (FIT_SAMPLES * 4))
    idx = np.arange(0, n, step)
    p = xyz[idx].astype(np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(p).all(axis=1) & (p[:, 2] > 0.05)
    idx, p = idx[ok][:FIT_SAMPLES * 2], p[ok][:FIT_SAMPLES * 2]
    if len(idx) < MIN_FIT:
        return None
    u, v = (idx % width).astype(np.float64), (idx // width).astype(np.float64)
    a = p[:, 0] / p[:, 2]
    b = p[:, 1] / p[:, 2]
    if np.ptp(a) < 1e-6 or np.ptp(b) < 1e-6:
        return None
    (fx, cx), *_ = np.linalg.lstsq(np.column_stack([a, np.ones_like(a)]), u, rcond=None)
    (fy, cy), *_ = np.linalg.lstsq(np.column_stack([b, np.ones_like(b)]), v, rcond=None)
    if not (fx > 0 and fy > 0 and all(map(math.isfinite, (fx, fy, cx, cy)))):
        return None
    return Camera(float(fx), float(fy), float(cx), float(cy), width, height, True)


def _virtual(xyz: np.ndarray) -> Camera:
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(xyz).all(axis=1) & (xyz[:, 2] > 0.05)
    p = xyz[ok][:: max(1, int(ok.sum()) // 20000)].astype(np.float64)
    if len(p) == 0:
        raise PictureError("the cloud has no point in front of the camera")
    ax = float(np.percentile(np.abs(p[:, 0] / p[:, 2]), 95)) or 1.0
    ay = float(np.percentile(np.abs(p[:, 1] / p[:, 2]), 95)) or 1.0
    f = 0.9 * min(VIRTUAL_WIDTH / 2 / ax, VIRTUAL_HEIGHT / 2 / ay)
    return Camera(f, f, VIRTUAL_WIDTH / 2, VIRTUAL_HEIGHT / 2, VIRTUAL_WIDTH, VIRTUAL_HEIGHT, False)


def step_for(cam: Camera, max_width: int) -> int:
    """The slicing step that brings the camera's image to at most ``max_width`` pixels wide."""
    return max(1, -(-cam.width // max(1, max_width)))
