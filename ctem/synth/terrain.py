"""The yard's ground: its extent, the terrain patches (a warped, weighted Voronoi partition with irregular
boundaries, some anchored on the ground the camera sees) and the heightfield; the class of any point.

A part of :class:`ctem.synth.yard.Yard` (a mixin: the yard's state lives on the yard)."""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d
from scipy.spatial import ConvexHull, QhullError

from ctem.synth.hall import FLOOR_Z
from ctem.synth.noise import fbm

YARD_X, YARD_Y = 8.0, 6.0
YARD_X, YARD_Y = 8.0, 6.0
TEXEL = 0.004  # m per texel of the yard's texture rasters
GRID = 0.025  # m between terrain mesh vertices
# terrain types of the yard surface, in the order of the class names they map to
TERRAIN_NAMES = ("soil", "stony soil", "gravel", "bedrock")
SOIL, STONY, GRAVEL, BEDROCK = range(4)
SOIL, STONY, GRAVEL, BEDROCK = range(4)
SOIL, STONY, GRAVEL, BEDROCK = range(4)
SOIL, STONY, GRAVEL, BEDROCK = range(4)
ROCK_NAME, BACKGROUND_NAME = "rock", "background"
ROCK_NAME, BACKGROUND_NAME = "rock", "background"
ANCHOR_WEIGHT = 0.6  # m: head start of the anchor patches (those in view) in the weighted Voronoi partition
ANCHOR_CLEARANCE = 1.0  # m other patches' seeds keep from the anchors


class Terrain:
    """The yard's ground: its extent, the terrain patches (a warped, weighted Voronoi partition with irregular"""

    # ------------------------------------------------------------------------------------------
    # terrain patches: a warped, weighted Voronoi partition with irregular boundaries
    def _make_patches(self, view_points: np.ndarray | None) -> None:
        rng = self.rng
        h, w = self.th, self.tw
        ys, xs = np.meshgrid((np.arange(h, dtype=np.float32) + 0.5) * np.float32(TEXEL),
                             (np.arange(w, dtype=np.float32) + 0.5) * np.float32(TEXEL), indexing="ij")
        warp = 0.35
        wx = warp * fbm(rng, (h, w), 3, 4)
        wy = warp * fbm(rng, (h, w), 3, 4)
        anchors = self._anchors(view_points)
        k = len(anchors)
        n_other = int(rng.integers(7, 13))
        types = np.concatenate([np.concatenate([np.zeros(0, np.int64)] + [rng.permutation(4) for _ in range(k // 4)]),
                                rng.choice(4, n_other, p=[0.42, 0.22, 0.18, 0.18])])
        seeds = np.concatenate([anchors, rng.uniform([0, 0], [YARD_X, YARD_Y], (n_other, 2))])
        weight = np.concatenate([np.full(k, ANCHOR_WEIGHT),
                                 rng.uniform(0.0, 0.3, n_other) + np.where(types[k:] == SOIL, 0.25, 0.0)])
        for j in range(k, len(seeds)):  # other patches keep their distance from the anchors
            for _ in range(50):
                if k == 0 or np.min(np.hypot(*(seeds[:k] - seeds[j]).T)) > ANCHOR_CLEARANCE:
                    break
                seeds[j] = rng.uniform([0, 0], [YARD_X, YARD_Y])
        # the partition is taken in warped coordinates: an anchor's seed goes where the warp takes its own texel,
        # so that the texel (on the ground the camera sees) lies in the anchor's patch, not just near it
        if k:
            ti = np.clip((anchors[:, 1] / TEXEL).astype(int), 0, h - 1)
            tj = np.clip((anchors[:, 0] / TEXEL).astype(int), 0, w - 1)
            seeds[:k] = anchors + np.stack([wx[ti, tj], wy[ti, tj]], -1)
        xs += wx
        ys += wy
        best = np.full((h, w), np.inf, np.float32)
        patch = np.zeros((h, w), np.int32)
        dx, dy, d = np.empty_like(xs), np.empty_like(ys), np.empty_like(xs)
        closer = np.empty((h, w), bool)
        for j in range(len(seeds)):  # in place: the yard's largest rasters, once per seed
            np.subtract(xs, np.float32(seeds[j, 0]), out=dx)
            np.subtract(ys, np.float32(seeds[j, 1]), out=dy)
            np.hypot(dx, dy, out=d)
            d -= np.float32(weight[j])
            np.less(d, best, out=closer)
            np.copyto(best, d, where=closer)
            np.copyto(patch, j, where=closer)
        self.anchors = anchors  # (k, 2) world xy: one patch of each terrain type per four, in view
        self.patch = patch  # (th, tw) patch index per texel
        self.patch_types = types  # terrain type per patch
        self.terrain = self.patch_types[self.patch].astype(np.uint8)  # (th, tw) terrain type per texel

    def _anchors(self, view_points: np.ndarray | None) -> np.ndarray:
        """(4 m, 2) points of ``view_points`` spread over them (k-means centres, snapped to the nearest point), one
        group of four per ~6 m^2 of ground in view (at most three groups); none without view points."""
        if view_points is None or len(view_points) < 4:
            return np.zeros((0, 2))
        pts = np.unique(np.round(np.asarray(view_points, np.float64), 2), axis=0)
        if len(pts) < 4:
            return np.zeros((0, 2))
        try:
            area = ConvexHull(pts).volume
        except QhullError:  # all in a line
            area = 0.0
        k = min(4 * min(3, 1 + int(area / 6.0)), 4 * (len(pts) // 4))
        # a few rounds of Lloyd's k-means from a farthest-point start: deterministic, spread over the footprint
        centres = [pts[int(self.rng.integers(len(pts)))]]
        for _ in range(k - 1):
            d = np.min(np.linalg.norm(pts[:, None] - np.asarray(centres)[None], axis=-1), axis=1)
            centres.append(pts[int(np.argmax(d))])
        c = np.asarray(centres)
        for _ in range(10):
            nearest = np.argmin(np.linalg.norm(pts[:, None] - c[None], axis=-1), axis=1)
            c = np.stack([pts[nearest == j].mean(0) if np.any(nearest == j) else c[j] for j in range(k)])
        return pts[np.argmin(np.linalg.norm(pts[:, None] - c[None], axis=-1), axis=0)]

    # ------------------------------------------------------------------------------------------
    def _make_heights(self) -> None:
        rng = self.rng
        self.gx = np.arange(0.0, YARD_X + 1e-9, GRID)
        self.gy = np.arange(0.0, YARD_Y + 1e-9, GRID)
        rows, cols = len(self.gy), len(self.gx)
        z = 0.035 * fbm(rng, (rows, cols), 2.5, 3)  # gentle undulations
        # terrain type at grid nodes; bedrock slabs stand proud, gravel lies in low mounds
        ti = np.clip((self.gy / TEXEL).astype(int), 0, self.th - 1)
        tj = np.clip((self.gx / TEXEL).astype(int), 0, self.tw - 1)
        types = self.terrain[np.ix_(ti, tj)]
        raise_ = np.where(types == BEDROCK, rng.uniform(0.03, 0.05), 0.0) + np.where(types == GRAVEL, 0.01, 0.0)
        raise_ = cv2.GaussianBlur(raise_.astype(np.float32), (0, 0), 1.2)
        z = z + raise_
        z[0, :] = z[-1, :] = z[:, 0] = z[:, -1] = FLOOR_Z  # skirt down to the hall floor
        self.z = z.astype(np.float64)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world xy -> (n,) terrain surface height (exactly the rendered mesh; rocks not included)."""
        xy = np.asarray(xy, np.float64)
        fx = np.clip(xy[:, 0] / GRID, 0, len(self.gx) - 1 - 1e-9)
        fy = np.clip(xy[:, 1] / GRID, 0, len(self.gy) - 1 - 1e-9)
        c, r = fx.astype(int), fy.astype(int)
        u, v = fx - c, fy - r
        za, zb = self.z[r, c], self.z[r, c + 1]
        zc, zd = self.z[r + 1, c], self.z[r + 1, c + 1]
        lower = u + v <= 1.0  # triangle (a, b, c), else (b, d, c), as the mesh is split
        z1 = za + u * (zb - za) + v * (zc - za)
        z2 = zd + (1 - u) * (zc - zd) + (1 - v) * (zb - zd)
        return np.where(lower, z1, z2)

    def _texel(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xy = np.asarray(xy, np.float64)
        inside = (xy[:, 0] >= 0) & (xy[:, 0] < YARD_X) & (xy[:, 1] >= 0) & (xy[:, 1] < YARD_Y)
        j = np.clip((xy[:, 0] / TEXEL).astype(int), 0, self.tw - 1)
        i = np.clip((xy[:, 1] / TEXEL).astype(int), 0, self.th - 1)
        return i, j, inside

    def patch_at(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world xy -> (n,) terrain patch index (-1 outside the yard); rocks are ignored."""
        i, j, inside = self._texel(xy)
        return np.where(inside, self.patch[i, j], -1)

    def class_at(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world xy -> (n,) class id of what covers the ground there (rock where a rock does)."""
        xy = np.asarray(xy, np.float64)
        i, j, inside = self._texel(xy)
        out = np.where(inside, self.class_ids[self.terrain[i, j]], self.background_id).astype(np.uint8)
        # a vertical ray from above tells whether a rock covers the point
        origins = np.concatenate([xy, np.full((len(xy), 1), 3.0)], 1)
        rays = np.concatenate([origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1))], 1).astype(np.float32)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        gid = hit["geometry_ids"].numpy()
        out[gid == self.gid_rocks] = self.rock_id
        return out

    @property
    def slope(self) -> np.ndarray:
        """(th, tw, 2) float32 gradient (dh/dx, dh/dy) of the surface's fine relief, for shading."""
        if self._albedo is None:
            self._make_textures()
        return self._slope
