"""The streaming fuser: frames in one at a time, per-cell sums out; memory set by the grid, not the trial.

Per frame (vectorised numpy): the pixels with depth in (0, max_range] are back-projected
(``p_camera = depth * K^-1 (u, v, 1)``, pixel centres at integer coordinates), moved to the map frame
(``p_map = R_map_world @ T_world_camera @ p_camera``) and binned to cells on flat cell indices
(``row * columns + column``; counted on the frame's bounding box of cells, then ``np.bincount`` per cell). Per cell:

* ``points``: pixels that fell in it; ``frames``: frames with at least one of them (the *observations*);
* height: mean and the population standard deviation of map z, merged frame by frame (Chan et al.'s pairwise
  update of count, mean and sum of squared deviations: stable, no large sums of squares);
* class votes: per class, the sum of the weights of the labelled pixels in it (weight = the pixel's confidence
  for propagated labels, 1 otherwise; unlabelled pixels vote for nothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera

BOX_PER_POINT = 8
"""Cells of a frame's bounding box per mapped point up to which the cells are counted on the box, not sorted."""


@dataclass(frozen=True)
class GridSpec:
    """A grid on the map's xy plane: cell (row r, column c) covers x in [x0 + c cell, x0 + (c + 1) cell) and
    y in [y0 + r cell, y0 + (r + 1) cell); ``x0``, ``y0`` are whole multiples of ``cell``."""

    x0: float
    y0: float
    cell: float
    rows: int
    cols: int

    @property
    def cells(self) -> int:
        return self.rows * self.cols

    @classmethod
    def around(cls, xy: np.ndarray, reach: float, cell: float) -> GridSpec:
        """The grid covering every point within ``reach`` m of the points ``xy`` (n, 2), aligned to ``cell``."""
        xy = np.asarray(xy, np.float64)
        lo = np.floor((xy.min(axis=0) - reach) / cell)
        hi = np.floor((xy.max(axis=0) + reach) / cell) + 1
        cols, rows = (hi - lo).astype(np.int64)
        return cls(float(lo[0] * cell), float(lo[1] * cell), float(cell), int(rows), int(cols))

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) x and y of every cell's centre."""
        x = self.x0 + (np.arange(self.cols) + 0.5) * self.cell
        y = self.y0 + (np.arange(self.rows) + 0.5) * self.cell
        return np.meshgrid(x, y)

    def crop(self, r0: int, r1: int, c0: int, c1: int) -> GridSpec:
        return GridSpec(self.x0 + c0 * self.cell, self.y0 + r0 * self.cell, self.cell, r1 - r0, c1 - c0)


def max_ray_slope(camera: PinholeCamera) -> float:
    """The largest |ray| / z over the image (at a corner): a pixel of z-depth d lies within d x this of the camera."""
    u = np.array([-0.5, camera.width - 0.5])
    v = np.array([-0.5, camera.height - 0.5])
    x = (u - camera.cx) / camera.fx
    y = (v - camera.cy) / camera.fy
    return float(math.sqrt(1.0 + np.max(x**2) + np.max(y**2)))


def _cells_of(row: np.ndarray, col: np.ndarray, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """(cells, inv): the sorted flat indices of the cells the points (row, col) fall in and each point's position
    in them (``np.unique(row * cols + col, return_inverse=True)``). Counted on the points' bounding box of cells
    (``np.bincount``: linear in points + box) rather than sorted (n log n, the bulk of a 960x540 frame's cost);
    a box over :data:`BOX_PER_POINT` cells a point (a sparse frame on a fine grid) falls back to the sort."""
    r0, c0 = int(row.min()), int(col.min())
    bw = int(col.max()) - c0 + 1
    box = (int(row.max()) - r0 + 1) * bw
    if box > BOX_PER_POINT * row.size:
        cells, inv = np.unique(row * cols + col, return_inverse=True)
        return cells, inv.ravel()
    local = (row - r0) * bw + (col - c0)
    hit = np.flatnonzero(np.bincount(local, minlength=box))
    compact = np.zeros(box, np.int64)
    compact[hit] = np.arange(hit.size)
    return (r0 + hit // bw) * cols + (c0 + hit % bw), compact[local]


class Fuser:
    """Per-cell accumulators of one trial's map (see the module); :meth:`add` one frame at a time."""

    def __init__(self, grid: GridSpec, camera: PinholeCamera, num_classes: int, max_range: float) -> None:
        self.grid = grid
        self.k = int(num_classes)
        self.max_range = float(max_range)
        self.rays = np.ascontiguousarray(camera.rays().reshape(-1, 3).T, np.float64)  # (3, H W): rows gather fast
        n = grid.cells
        self.points = np.zeros(n, np.int64)
        self.frames = np.zeros(n, np.int64)
        self.mean = np.zeros(n, np.float64)
        self.m2 = np.zeros(n, np.float64)
        self.votes = np.zeros((n, self.k), np.float64)

    def add(self, depth: np.ndarray, T_map_camera: np.ndarray, channel: np.ndarray | None,
            weight: np.ndarray | None = None) -> int:
        """Fuse one frame: depth (H, W) float metres (0 = invalid), T_map_camera (4, 4), channel (H, W) uint8
        class channel 0..K-1 per pixel (255 = unlabelled; None: no labels), weight (H, W) float in [0, 1] or None
        (all 1). Returns the pixels mapped."""
        d = np.asarray(depth, np.float64).ravel()
        valid = (d > 0) & (d <= self.max_range)
        idx = np.flatnonzero(valid)
        if idx.size == 0:
            return 0
        T = np.asarray(T_map_camera, np.float64)
        dv = d[idx]
        rx, ry, rz = self.rays[0, idx], self.rays[1, idx], self.rays[2, idx]
        # p_map = R (d ray) + t, one axis at a time on flat arrays ((n, 3) @ (3, 3) is several times slower)
        x, y, z = ((T[i, 0] * rx + T[i, 1] * ry + T[i, 2] * rz) * dv + T[i, 3] for i in range(3))
        g = self.grid
        col = np.floor((x - g.x0) / g.cell).astype(np.int64)
        row = np.floor((y - g.y0) / g.cell).astype(np.int64)
        inside = (col >= 0) & (col < g.cols) & (row >= 0) & (row < g.rows)
        if not inside.all():  # only by rounding at the grid's edge: the grid covers max_range around the path
            idx, z, col, row = idx[inside], z[inside], col[inside], row[inside]
            if idx.size == 0:
                return 0
        cells, inv = _cells_of(row, col, g.cols)
        nb = np.bincount(inv, minlength=cells.size).astype(np.int64)
        mb = np.bincount(inv, weights=z, minlength=cells.size) / nb
        m2b = np.bincount(inv, weights=(z - mb[inv]) ** 2, minlength=cells.size)
        na = self.points[cells]
        ma = self.mean[cells]
        n = na + nb
        delta = mb - ma
        self.mean[cells] = ma + delta * (nb / n)
        self.m2[cells] = self.m2[cells] + m2b + delta**2 * (na * nb / n)
        self.points[cells] = n
        self.frames[cells] += 1
        if channel is not None:
            ch = np.asarray(channel).ravel()[idx].astype(np.int64)
            w = np.ones(idx.size) if weight is None else np.asarray(weight, np.float64).ravel()[idx]
            lab = (ch != 255) & (w > 0)
            if (ch[lab] >= self.k).any():
                raise CtemError(f"class channel {int(ch[lab].max())} outside 0..{self.k - 1}")
            v = np.bincount(inv[lab] * self.k + ch[lab], weights=w[lab], minlength=cells.size * self.k)
            self.votes[cells] += v.reshape(cells.size, self.k)
        return int(idx.size)

    def grids(self) -> dict[str, np.ndarray]:
        """The per-cell results as (rows, cols) grids: points, frames, height_mean, height_std (NaN unobserved),
        votes (rows, cols, K)."""
        g = self.grid
        seen = self.points > 0
        mean = np.where(seen, self.mean, np.nan)
        std = np.where(seen, np.sqrt(np.maximum(self.m2, 0.0) / np.maximum(self.points, 1)), np.nan)
        return {
            "points": self.points.reshape(g.rows, g.cols),
            "frames": self.frames.reshape(g.rows, g.cols),
            "height_mean": mean.reshape(g.rows, g.cols),
            "height_std": std.reshape(g.rows, g.cols),
            "votes": self.votes.reshape(g.rows, g.cols, self.k),
        }


__all__ = ["Fuser", "GridSpec", "max_ray_slope"]
