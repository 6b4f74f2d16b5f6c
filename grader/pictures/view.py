"""A frame at its picture's resolution: the points the picture keeps, their pixels and colours."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grader.pictures.camera import Camera, fit_camera, step_for
from grader.recordings.model import Cloud

NO_DEPTH = 0.5  # brightness kept by pixels with no depth, so holes in the depth image show
BACKGROUND = 24  # grey of a virtual camera's pixels that no point lands on
BAND = 16  # picture rows sampled together (a band of a 1280-wide cloud is ~250 kB, in cache)


@dataclass
class View:
    """The points one picture shows, sampled once so every overlay works on the same few.

    An organized cloud keeps every ``step``-th pixel of its grid: point ``i`` of the view is
    pixel ``i`` of the picture (a 1280×720 frame pictured 640 wide keeps 230k of its 921k
    points, 320 wide 58k). A cloud without a grid keeps all its points, each projected to the
    pixel it lands on through the virtual camera.

    Per-point work (plane membership, tints) is done on :attr:`cols` and arrays sampled with
    :meth:`take`, never on the full cloud. The coordinates are kept as three contiguous
    columns: a test on x alone then reads 4 bytes a point, not a 12-byte stride.
    """

    cloud: Cloud
    cam: Camera  # at full size
    step: int
    small: Camera  # at the picture's size
    cols: np.ndarray  # (3, P) float32, C-contiguous: x, y and z of the points the picture shows
    max_width: int  # the picture's width limit the view was sampled for
    _pixel: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def of(cls, cloud: Cloud, cam: Camera, max_width: int) -> View:
        """Sample a cloud for a picture at most ``max_width`` pixels wide.

        Args:
            cloud: The input cloud.
            cam: Its camera at full size (:func:`grader.pictures.camera.fit_camera`).
            max_width: The picture's width limit.

        Returns:
            The view.
        """
        if cam.organized and (cam.width, cam.height) != (cloud.width, cloud.height):
            cam = fit_camera(cloud)  # a frame of another size than the one fitted
        step = step_for(cam, max_width) if cam.organized else 1
        small = cam.scaled(step)
        xyz = np.asarray(cloud.xyz, np.float32).reshape(-1, 3)
        if cam.organized:
            grid = xyz.reshape(cloud.height, cloud.width, 3)
            cols = np.empty((3, small.height, small.width), np.float32)
            # A band of rows at a time, so the three column copies read it from cache, not
            # the 11 MB cloud from memory three times.
            for y in range(0, small.height, BAND):
                band = grid[y * step:(y + BAND) * step:step, ::step]
                for i in range(3):
                    cols[i, y:y + BAND] = band[..., i]
            cols = cols.reshape(3, -1)
        else:
            cols = np.ascontiguousarray(xyz.T)
        return cls(cloud, cam, step, small, cols, max_width)

    def __len__(self) -> int:
        """The number of points the view keeps."""
        return self.cols.shape[1]

    @property
    def xyz(self) -> np.ndarray:
        """The view's points as (P, 3) rows (a copy)."""
        return np.ascontiguousarray(self.cols.T)

    @property
    def shape(self) -> tuple[int, int]:
        """The picture's ``(height, width)`` in pixels."""
        return self.small.height, self.small.width

    def take(self, values: np.ndarray) -> np.ndarray:
        """A per-input-point array (e.g. truth labels) sampled like the view's points.

        Args:
            values: One value (or row) per point of the input cloud.

        Returns:
            One per point of the view, C-contiguous.
        """
        v = np.asarray(values)
        if not self.cam.organized:
            return v
        c = self.cloud
        return _every(v.reshape(c.height, c.width, *v.shape[1:]), self.step).reshape(
            -1, *v.shape[1:])

    def pixels(self) -> np.ndarray | None:
        """The flat pixel each view point lands on (-1 off the picture); None when point i is
        pixel i (an organized cloud)."""
        if self.cam.organized:
            return None
        if self._pixel is None:
            u, v, ok = self.small.project(self.xyz)
            ui, vi, inside = project_inside(u, v, ok, self.small)
            pix = np.full(len(self), -1, np.int64)
            pix[inside] = vi * self.small.width + ui
            self._pixel = pix
        return self._pixel

    def holes(self) -> np.ndarray | None:
        """Which pixels have no depth (organized clouds only), as a flat mask; None if none."""
        if not self.cam.organized:
            return None
        z = self.cols[2]
        with np.errstate(invalid="ignore"):
            hole = ~((z > 0) & (z < np.inf))  # NaN compares false: no depth
        return hole if hole.any() else None

    def image(self) -> np.ndarray:
        """The camera's view as an (H, W, 3) uint8 image, before any overlay (holes not dimmed).

        Organized clouds give their colours directly; other clouds are splatted through the
        virtual camera, nearest point on top. Clouds without colour are shaded by depth.

        Returns:
            A new C-contiguous image the caller may draw on.
        """
        h, w = self.shape
        c = self.cloud
        if self.cam.organized:
            if c.rgb is None:
                return _shade(self.cols[2]).reshape(h, w, 3)
            rgb = np.ascontiguousarray(c.rgb, np.uint8).reshape(c.height, c.width, 3)
            return _every(rgb, self.step)  # a copy: the overlays draw on it, never on the cloud
        img = np.full((h, w, 3), BACKGROUND, np.uint8)
        pix = self.pixels()
        sel = np.flatnonzero(pix >= 0)
        if not len(sel):
            return img
        colours = (np.asarray(c.rgb, np.uint8).reshape(-1, 3)[sel] if c.rgb is not None
                   else _shade(self.cols[2, sel]))
        vi, ui = np.divmod(pix[sel], w)
        # 2x2 splats so a sparse cloud reads as surfaces; far first, so the nearest is written last.
        offsets = ((0, 0), (1, 0), (0, 1), (1, 1))
        uu = np.concatenate([np.minimum(ui + du, w - 1) for du, _ in offsets])
        vv = np.concatenate([np.minimum(vi + dv, h - 1) for _, dv in offsets])
        order = np.argsort(-np.tile(self.cols[2, sel], len(offsets)), kind="stable")
        img[vv[order], uu[order]] = np.tile(colours, (len(offsets), 1))[order]
        return img


def _every(grid: np.ndarray, step: int) -> np.ndarray:
    """Every ``step``-th row and column of an (H, W, ...) grid, as a C-contiguous copy."""
    a = np.ascontiguousarray(grid)
    if a.ndim == 3 and a.shape[2] > 1:
        # Each pixel's values as one opaque item: the strided copy moves whole pixels, 2-3x
        # faster than NumPy's per-element strided copy.
        item = np.dtype((np.void, a.shape[2] * a.itemsize))
        return a.view(item)[::step, ::step].copy().view(a.dtype).reshape(
            -(-a.shape[0] // step), -(-a.shape[1] // step), a.shape[2])
    return a[::step, ::step].copy()


def _shade(depth: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        g = np.clip(255.0 - np.nan_to_num(depth, nan=10.0) * 60.0, 40, 230).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=-1)


def project_inside(u: np.ndarray, v: np.ndarray, ok: np.ndarray, cam: Camera
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Round projected coordinates to pixels and keep those on the picture.

    Args:
        u: Pixel columns (:meth:`Camera.project`).
        v: Pixel rows.
        ok: Which points are in front of the camera.
        cam: The camera whose picture they land on.

    Returns:
        ``(columns, rows, inside)``: integer pixels of the points on the picture, and which
        points those are.
    """
    ui = np.round(np.where(ok, u, -1.0)).astype(np.int64)
    vi = np.round(np.where(ok, v, -1.0)).astype(np.int64)
    ok = ok & (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
    return ui[ok], vi[ok], ok
