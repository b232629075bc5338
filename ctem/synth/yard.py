"""The emulated-Mars yard: terrain heightfield, terrain patches, rocks, the hall around it, and rendering.

World frame: z up; the yard spans x in [0, 8] m, y in [0, 6] m; the hall floor lies at ``FLOOR_Z``.

Each trial re-arranges the yard (patches, rocks) and its light, as the paper's trials do; the materials stay
the same yard's (a trial only moistens the sand by a percent or two). Every class shows in every trial: one
patch of each terrain type (one group of four per ~6 m^2 of ground in view) is anchored on the ground the camera
sees, and a few rocks too (:class:`Yard`'s ``view_points``). Appearance comes from per-class procedural
materials whose features a 135x240 image still resolves at a few metres: smooth sand with wind ripples 8-15 cm
apart (soil); the same sand with stones of 2-6 cm over a fifth of it (stony soil); packed stones of 1-4 cm over
a dark bed (gravel); dark slabs 20-60 cm across, tilted and tinted each, with strata and cracks (bedrock);
boulders of the bedrock's stone (rock); a hall of grey concrete, walls of their own finish each (one of the
sand's beige) and equipment (background). Colours overlap where the materials do (the stony soil's sand is the
soil's, the rocks' stone the bedrock's, the floor's greys the gravel's), and each trial has its own light, so
that colour alone does not label a trial: texture and context do (``docs/results.md`` gives the mIoU of a
per-pixel colour classifier, :mod:`ctem.seg.colour_baseline`, on the CTEM-sized set's test trials). Lambertian
shading with cast shadows and a per-trial light (direction; brightness within +-40 % and white balance within
+-12 %, as the hall's lamps and the camera's automatic exposure give on other days; ambient). Rendering casts
one ray per pixel centre with Open3D's ``RaycastingScene`` (CPU).

The driving wheels never meet a rock (rocks keep clear of the path) nor background (the path keeps inside the
yard, :mod:`ctem.synth.path`): they drive on soil, stony soil, gravel and bedrock, and bedrock, drivable in the
class map, gives them its own properties (stiff: N about 0.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ctem.geometry.camera import PinholeCamera
from ctem.io.classes import ClassMap
from ctem.synth.noise import fbm, smooth_noise, white

YARD_X, YARD_Y = 8.0, 6.0
FLOOR_Z = -0.10
TEXEL = 0.004  # m per texel of the yard's texture rasters
GRID = 0.025  # m between terrain mesh vertices
HALL = (-3.0, 11.0, -3.0, 9.0, 4.0)  # x0, x1, y0, y1, height

# terrain types of the yard surface, in the order of the class names they map to
TERRAIN_NAMES = ("soil", "stony soil", "gravel", "bedrock")
SOIL, STONY, GRAVEL, BEDROCK = range(4)
ROCK_NAME, BACKGROUND_NAME = "rock", "background"
ANCHOR_WEIGHT = 0.6  # m: head start of the anchor patches (those in view) in the weighted Voronoi partition
ANCHOR_CLEARANCE = 1.0  # m other patches' seeds keep from the anchors
ROCKS_IN_VIEW = 2  # rocks placed on the ground the camera sees, whatever else happens

# materials: linear albedo (the camera applies its gamma), the same in every trial
SAND = (0.50, 0.38, 0.25)
STONES = ((0.24, 0.21, 0.18), (0.32, 0.28, 0.24), (0.18, 0.16, 0.14), (0.40, 0.34, 0.27), (0.28, 0.26, 0.25))
GRAVEL_BED = (0.16, 0.145, 0.13)
GRAVEL_STONES = ((0.36, 0.34, 0.31), (0.27, 0.25, 0.23), (0.46, 0.42, 0.36), (0.22, 0.20, 0.18), (0.32, 0.28, 0.24),
                 (0.45, 0.36, 0.25))
BEDROCK_RGB = (0.30, 0.245, 0.20)  # the rocks are of the same stone
HALL_RGB = ((0.36, 0.36, 0.35), (0.62, 0.62, 0.63),  # floor (concrete), ceiling
            (0.52, 0.53, 0.55), (0.50, 0.40, 0.28), (0.09, 0.08, 0.08), (0.42, 0.44, 0.47))  # the four walls
EQUIPMENT_RGB = ((0.10, 0.12, 0.18), (0.06, 0.06, 0.06), (0.42, 0.42, 0.42), (0.45, 0.24, 0.08), (0.20, 0.28, 0.18))


@dataclass
class Render:
    """One rendered view. All arrays (H, W[, 3])."""

    color: np.ndarray  # float32 RGB in [0, 1], before sensor noise
    depth: np.ndarray  # float32 true z-depth in metres (inf where nothing was hit)
    label: np.ndarray  # uint8 class ids
    incidence: np.ndarray  # float32 angle between ray and surface normal, radians


def _mesh(vertices: np.ndarray, triangles: np.ndarray) -> tuple[o3d.core.Tensor, o3d.core.Tensor]:
    return (
        o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(triangles, np.uint32)),
    )


def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])


def _sample(image: np.ndarray, u: np.ndarray, v: np.ndarray, border: int) -> np.ndarray:
    """Bilinear lookup of ``image`` at float texel coordinates (n,) -> (n, C) or (n,)."""
    n = len(u)
    cols = 1024
    rows = max(1, -(-n // cols))
    mu = np.zeros(rows * cols, np.float32)
    mv = np.zeros(rows * cols, np.float32)
    mu[:n], mv[:n] = u, v
    out = cv2.remap(image, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=border)
    return out.reshape((rows * cols,) + image.shape[2:])[:n]


def _sphere(resolution: int = 12) -> tuple[np.ndarray, np.ndarray]:
    m = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=resolution)
    return np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64)


class Yard:
    """One arrangement of the yard, drawn from ``rng``.

    ``avoid`` is an (n, 2) polyline (the rover's path) that rocks keep clear of, and ``view_points`` (n, 2)
    points of the ground the camera sees, nearest first (:func:`ctem.synth.generate.view_footprint`): the anchor
    patches, one of each terrain type per group of four, sit at k-means centres of them, ``ROCKS_IN_VIEW`` rocks
    of 25-50 cm on the nearer half of them and most others near them, so that every class shows and rocks
    occlude.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        classes: ClassMap,
        avoid: np.ndarray | None = None,
        view_points: np.ndarray | None = None,
    ) -> None:
        self.rng = rng
        self.class_ids = np.array([classes.id_of(n) for n in TERRAIN_NAMES], np.uint8)
        self.rock_id = np.uint8(classes.id_of(ROCK_NAME))
        self.background_id = np.uint8(classes.id_of(BACKGROUND_NAME))
        self.tw, self.th = int(round(YARD_X / TEXEL)), int(round(YARD_Y / TEXEL))
        self._make_patches(view_points)
        self._make_heights()
        # textures are the costly part and only rendering needs them: made on first use, from their own
        # random stream, so that the yard is the same whether or not (and when) they are made
        self._texture_seed = int(rng.integers(2**63))
        self._albedo: np.ndarray | None = None
        self._make_rocks(avoid, view_points)
        self._make_hall()
        self._make_light()
        self._build_scenes()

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

    # ------------------------------------------------------------------------------------------
    # textures: albedo (th, tw, 3) and detail height gradients for shading
    @property
    def albedo(self) -> np.ndarray:
        """(th, tw, 3) float32 albedo of the yard's surface (made on first use)."""
        if self._albedo is None:
            self._make_textures()
        return self._albedo

    @property
    def slope(self) -> np.ndarray:
        """(th, tw, 2) float32 gradient (dh/dx, dh/dy) of the surface's fine relief, for shading."""
        if self._albedo is None:
            self._make_textures()
        return self._slope

    def _make_textures(self) -> None:
        rng = np.random.default_rng(self._texture_seed)
        th, tw = self.th, self.tw
        shape = (th, tw)
        # the same materials in every trial (the yard's sand, stones and slabs); a trial only moistens or dries the
        # sand a little. Light, layout and path are what trials change.
        tint = rng.uniform(0.98, 1.02, 3).astype(np.float32)
        low = fbm(rng, shape, 6, 4)  # large-scale colour variation
        grain = white(rng, shape)
        yy, xx = np.meshgrid(np.arange(th, dtype=np.float32) * np.float32(TEXEL),
                             np.arange(tw, dtype=np.float32) * np.float32(TEXEL), indexing="ij")
        t = self.terrain
        albedo = np.zeros((th, tw, 3), np.float32)
        height = np.zeros(shape, np.float32)  # detail relief in metres, for shading only

        def palette(rgb, spread, m, extra):
            base = np.asarray(rgb, np.float32) * tint
            return base[None, :] * ((1.0 + spread * low[m]) * (1.0 + extra))[:, None]

        # soil: fine sand, smooth but for wind ripples 8-15 cm apart, a few millimetres high
        ang = rng.uniform(0, np.pi)
        wave = np.float32(2 * np.pi / rng.uniform(0.08, 0.15))
        ripple_phase = 3.0 * smooth_noise(rng, shape, 20)
        ripple_amp = 0.003 * (1.0 + 0.35 * smooth_noise(rng, shape, 10))
        m = t == SOIL
        ripples = ripple_amp[m] * np.sin((np.cos(ang) * xx[m] + np.sin(ang) * yy[m]) * wave + ripple_phase[m])
        albedo[m] = palette(SAND, 0.10, m, 0.03 * grain[m])
        height[m] = ripples

        # stony soil: the same sand, flattened by the stones, with stones of 2-6 cm scattered over a fifth of it,
        # darker and greyer than the sand
        m = t == STONY
        albedo[m] = palette(SAND, 0.10, m, 0.03 * grain[m] - 0.04)
        height[m] = 0.3 * ripple_amp[m] * np.sin((np.cos(ang) * xx[m] + np.sin(ang) * yy[m]) * wave + ripple_phase[m])
        self._stones(rng, albedo, height, m, density=0.22, radius=(2.5, 7.5), relief=0.012, colors=STONES)

        # gravel: stones of 1-4 cm packed over a dark bed, a mix of the stones' colours and some sandy ones
        m = t == GRAVEL
        albedo[m] = palette(GRAVEL_BED, 0.08, m, 0.05 * grain[m])
        self._stones(rng, albedo, height, m, density=1.5, radius=(1.5, 5.0), relief=0.010, colors=GRAVEL_STONES)

        # bedrock: dark slabs 20-60 cm across, each tilted and tinted a little, with layered bands, parted by
        # cracks 1-3 cm wide
        m = t == BEDROCK
        if np.any(m):
            ii, jj = np.nonzero(m)
            area = len(ii) * TEXEL**2
            count = max(4, int(area / 0.09))
            box_lo, box_hi = np.array([jj.min(), ii.min()]), np.array([jj.max(), ii.max()]) + 1
            centres = rng.uniform(box_lo, box_hi, (count, 2))
            dist, cell = cKDTree(centres).query(np.stack([jj, ii], 1).astype(np.float64), k=2)
            gap = (dist[:, 1] - dist[:, 0]) * TEXEL  # m from the slab's edge (half the distance between two)
            width = 0.006 * (1.0 + 0.5 * smooth_noise(rng, shape, 16)[m])  # half-width of a crack
            crack = gap < width
            slab = cell[:, 0]
            slab_tint = rng.uniform(0.85, 1.15, count).astype(np.float32)
            tilt = rng.normal(0, 0.04, (count, 2)).astype(np.float32)
            band_ang = rng.uniform(0, np.pi)
            period = np.float32(2 * np.pi / rng.uniform(0.05, 0.12))
            wobble = 0.05 * smooth_noise(rng, shape, 8)[m]
            strata = np.sin((np.cos(band_ang) * xx[m] + np.sin(band_ang) * yy[m] + wobble) * period)
            rock = palette(BEDROCK_RGB, 0.08, m, 0.06 * strata + 0.02 * grain[m]) * slab_tint[slab, None]
            rock[crack] *= 0.4
            albedo[m] = rock
            cx, cy = centres[slab, 0] * TEXEL, centres[slab, 1] * TEXEL
            height[m] = (tilt[slab, 0] * (xx[m] - cx) + tilt[slab, 1] * (yy[m] - cy) + 0.0008 * strata
                         - 0.008 * np.clip(1.0 - gap / (2 * width), 0, 1))

        gy, gx = np.gradient(cv2.GaussianBlur(height, (0, 0), 0.8), TEXEL)
        self._slope = np.stack([gx, gy], -1).astype(np.float32)
        self._albedo = np.clip(albedo, 0, 1).astype(np.float32)

    def _stones(self, rng, albedo, height, mask, density, radius, relief, colors) -> None:
        """Scatter ellipses of ``radius`` (min, max) texels over ``density`` times the area of ``mask``, each of
        one of ``colors`` (linear RGB) and domed up to ``relief`` m high, with a darker rim (the stone's shaded
        side at a texel or so)."""
        ii, jj = np.nonzero(mask[::4, ::4])
        if len(ii) == 0:
            return
        area = mask.sum()
        mean_r = 0.5 * (radius[0] + radius[1])
        count = int(density * area / (np.pi * mean_r**2))
        pick = rng.integers(0, len(ii), count)
        cy = ii[pick] * 4 + rng.integers(0, 4, count)
        cx = jj[pick] * 4 + rng.integers(0, 4, count)
        rad = rng.uniform(radius[0], radius[1], (count, 2))
        rot = rng.uniform(0, 180, count)
        pal = np.asarray(colors, np.float32)
        col = pal[rng.integers(0, len(pal), count)] * rng.uniform(0.8, 1.2, (count, 1)).astype(np.float32)
        hgt = (relief * rng.uniform(0.5, 1.0, count)).astype(np.float32)
        ids = np.zeros(height.shape, np.int32)
        for k in range(count):  # later stones lie on earlier ones
            cv2.ellipse(ids, (int(cx[k]), int(cy[k])), (int(rad[k, 0]), int(rad[k, 1])), rot[k], 0, 360, k + 1, -1)
        ids[~mask] = 0
        # distance to the stone's outline (another stone's edge, the bed, the patch border): a dome and a rim
        edge = np.zeros(ids.shape, bool)
        edge[:-1] |= ids[:-1] != ids[1:]
        edge[1:] |= ids[:-1] != ids[1:]
        edge[:, :-1] |= ids[:, :-1] != ids[:, 1:]
        edge[:, 1:] |= ids[:, :-1] != ids[:, 1:]
        inner = cv2.distanceTransform(((ids > 0) & ~edge).astype(np.uint8), cv2.DIST_L2, 3)
        on = ids > 0
        k = ids[on] - 1
        d = inner[on]
        albedo[on] = col[k] * np.where(d < 1.0, 0.65, 1.0)[:, None]
        height[on] = height[on] + hgt[k] * np.sqrt(np.clip(d / np.maximum(rad[k].min(1), 1.0), 0.0, 1.0))

    # ------------------------------------------------------------------------------------------
    def _make_rocks(self, avoid: np.ndarray | None, view_points: np.ndarray | None) -> None:
        rng = self.rng
        n = int(rng.integers(10, 17))
        base_v, base_f = _sphere(12)
        verts, faces, tints, centers, radii = [], [], [], [], []
        offset = 0
        tries = 0
        seen = view_points is not None and len(view_points) > 0
        while len(centers) < n and tries < 2000:
            tries += 1
            size = rng.uniform(0.10, 0.50)  # largest dimension, m
            if seen and len(centers) < ROCKS_IN_VIEW and tries < 1500:
                # the first ones right where the camera looks, on the nearer half of the ground it sees
                size = rng.uniform(0.25, 0.50)
                p = view_points[rng.integers(max(1, len(view_points) // 2))] + rng.normal(0, 0.1, 2)
            elif seen and rng.random() < 0.75:
                p = view_points[rng.integers(len(view_points))] + rng.normal(0, 0.8, 2)
            else:
                p = rng.uniform([0.3, 0.3], [YARD_X - 0.3, YARD_Y - 0.3])
            r = size / 2
            if not (r + 0.05 < p[0] < YARD_X - r - 0.05 and r + 0.05 < p[1] < YARD_Y - r - 0.05):
                continue
            # the wheels' contact points (0.25 m either side of the path) never meet a rock: rocks keep 0.45 m + their
            # half size from the path (their footprint lies within sqrt(2) half sizes of the centre)
            if avoid is not None and len(avoid) and np.min(np.hypot(*(avoid - p).T)) < 0.45 + r:
                continue
            if len(self.anchors) and np.min(np.hypot(*(self.anchors - p).T)) < 0.15 + 1.5 * r:
                continue  # nor hide the anchor patches' own texels
            if centers and np.min(np.hypot(*(np.asarray(centers) - p).T) - np.asarray(radii)) < r + 0.05:
                continue
            # irregular shape: a sphere displaced by random low-order harmonics, then squashed
            dirs = base_v / np.linalg.norm(base_v, axis=1, keepdims=True)
            disp = np.zeros(len(dirs))
            for _ in range(6):
                k = rng.normal(size=3)
                disp += rng.uniform(0.05, 0.15) * np.sin(dirs @ (k * rng.uniform(1.0, 3.0)) + rng.uniform(0, 6.3))
            shape = dirs * (1.0 + disp)[:, None]
            scale = np.array([1.0, rng.uniform(0.6, 1.0), rng.uniform(0.45, 0.8)]) * r
            shape = shape * scale / np.abs(shape).max(axis=0)
            yaw, tilt = rng.uniform(0, 2 * np.pi), rng.normal(0, 0.15, 2)
            from scipy.spatial.transform import Rotation

            R = Rotation.from_euler("zxy", [yaw, tilt[0], tilt[1]]).as_matrix()
            ground = float(self.height_at(p[None])[0])
            pos = np.array([p[0], p[1], ground + 0.55 * scale[2]])  # sunk into the ground a little
            verts.append(shape @ R.T + pos)
            faces.append(base_f + offset)
            offset += len(base_v)
            tints.append(np.full(len(base_f), len(centers)))
            centers.append(p)
            radii.append(r)
        self.rock_centers = np.asarray(centers)
        self.rock_radii = np.asarray(radii)
        self.rock_vertices = np.concatenate(verts)
        self.rock_faces = np.concatenate(faces)
        self.rock_face_rock = np.concatenate(tints)
        k = len(centers)
        self.rock_tints = (np.asarray(BEDROCK_RGB, np.float32) * rng.uniform(0.75, 1.25, (k, 1))
                           * (1.0 + rng.normal(0, 0.04, (k, 3)))).astype(np.float32)
        # smooth shading: per-vertex normals, interpolated at the hit with the barycentric coordinates
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(self.rock_vertices),
                                         o3d.utility.Vector3iVector(self.rock_faces))
        mesh.compute_vertex_normals()
        self.rock_vertex_normals = np.asarray(mesh.vertex_normals, np.float32)
        tile = 0.5 + 0.18 * fbm(rng, (256, 256), 8, 4) + 0.05 * white(rng, (256, 256))
        self.rock_tile = np.clip(tile, 0.1, 1.0).astype(np.float32)

    def _make_hall(self) -> None:
        rng = self.rng
        x0, x1, y0, y1, hz = HALL
        v = np.array([
            [x0, y0, FLOOR_Z], [x1, y0, FLOOR_Z], [x1, y1, FLOOR_Z], [x0, y1, FLOOR_Z],
            [x0, y0, hz], [x1, y0, hz], [x1, y1, hz], [x0, y1, hz],
        ])
        f = np.array([
            [0, 1, 2], [0, 2, 3],  # floor (faces 0, 1)
            [4, 6, 5], [4, 7, 6],  # ceiling
            [0, 4, 5], [0, 5, 1], [1, 5, 6], [1, 6, 2], [2, 6, 7], [2, 7, 3], [3, 7, 4], [3, 4, 0],  # walls
        ])
        verts, faces, kinds = [v], [f], [np.array([0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5])]
        # equipment boxes standing in the hall, outside the yard
        boxes = int(rng.integers(3, 7))
        for b in range(boxes):
            w, d, h = rng.uniform(0.4, 1.5, 3)
            side = rng.integers(4)
            cx = rng.uniform(x0 + 1, x1 - 1) if side < 2 else (x0 + 0.8 if side == 2 else x1 - 0.8)
            cy = (y0 + 0.8 if side == 0 else y1 - 0.8) if side < 2 else rng.uniform(y0 + 1, y1 - 1)
            box = o3d.geometry.TriangleMesh.create_box(w, d, h)
            bv = np.asarray(box.vertices) + [cx - w / 2, cy - d / 2, FLOOR_Z]
            faces.append(np.asarray(box.triangles) + sum(len(a) for a in verts))
            verts.append(bv)
            kinds.append(np.full(len(box.triangles), 6 + b))
        self.hall_vertices = np.concatenate(verts)
        self.hall_faces = np.concatenate(faces)
        self.hall_face_kind = np.concatenate(kinds)  # 0 floor, 1 ceiling, 2-5 walls (y0, x1, y1, x0), 6 + b box b
        # grey concrete floor, a light ceiling, walls of their own finish each (one of the sand's beige, one a dark
        # curtain), equipment of a few colours: the hall is told from the yard partly by its colour, partly by its
        # geometry and texture (the floor's greys are the gravel's, the beige wall's the sand's)
        equipment = np.asarray(EQUIPMENT_RGB, np.float32)[rng.integers(0, len(EQUIPMENT_RGB), boxes)]
        self.hall_colors = (np.concatenate([np.asarray(HALL_RGB, np.float32), equipment])
                            * rng.uniform(0.9, 1.1, (6 + boxes, 1))
                            * (1.0 + rng.normal(0, 0.02, (6 + boxes, 3)))).astype(np.float32)
        tile = 1.0 + 0.08 * fbm(rng, (512, 512), 16, 4) + 0.04 * white(rng, (512, 512))
        self.hall_tile = tile.astype(np.float32)

    def _make_light(self) -> None:
        rng = self.rng
        el, az = np.radians(rng.uniform(35, 75)), rng.uniform(0, 2 * np.pi)
        self.light_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        # trials are recorded on other days under the hall's lamps, the camera's exposure and white balance
        # automatic: brightness within +-40 %, each channel's gain within +-12 %
        self.brightness = float(rng.uniform(0.6, 1.4))
        self.ambient = float(rng.uniform(0.3, 0.45))
        self.light_color = rng.uniform(0.88, 1.12, 3).astype(np.float32)

    def _build_scenes(self) -> None:
        rows, cols = len(self.gy), len(self.gx)
        X, Y = np.meshgrid(self.gx, self.gy)
        tv = np.stack([X, Y, self.z], -1).reshape(-1, 3)
        tf = _grid_triangles(rows, cols)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.gid_terrain = self.scene.add_triangles(*_mesh(tv, tf))
        self.gid_rocks = self.scene.add_triangles(*_mesh(self.rock_vertices, self.rock_faces))
        self.gid_hall = self.scene.add_triangles(*_mesh(self.hall_vertices, self.hall_faces))
        self.terrain_scene = o3d.t.geometry.RaycastingScene()  # terrain alone, for occlusion checks
        self.terrain_scene.add_triangles(*_mesh(tv, tf))

    # ------------------------------------------------------------------------------------------
    def raycast(self, origins: np.ndarray, dirs: np.ndarray, terrain_only: bool = False) -> dict[str, np.ndarray]:
        """Cast (n, 3) rays; returns t_hit (in units of |dir|), geometry_ids, primitive_ids, normals."""
        rays = np.concatenate([origins, dirs], 1).astype(np.float32)
        scene = self.terrain_scene if terrain_only else self.scene
        out = scene.cast_rays(o3d.core.Tensor(rays))
        return {k: v.numpy() for k, v in out.items()}

    def _rays(self, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        """(H*W, 3) float32 camera-frame rays with z = 1 and their lengths, cached per camera."""
        key = (camera.width, camera.height, camera.K.tobytes())
        cache = self.__dict__.setdefault("_ray_cache", {})
        if key not in cache:
            d = camera.rays().reshape(-1, 3).astype(np.float32)
            cache.clear()
            cache[key] = (d, np.linalg.norm(d, axis=1))
        return cache[key]

    def _cast_view(self, camera: PinholeCamera, T_world_camera: np.ndarray):
        R = T_world_camera[:3, :3].astype(np.float32)
        t = T_world_camera[:3, 3].astype(np.float32)
        d_cam, d_norm = self._rays(camera)  # z = 1: t_hit is the z-depth
        d_world = d_cam @ R.T
        hit = self.raycast(np.broadcast_to(t, d_world.shape), d_world)
        missed = ~np.isfinite(hit["t_hit"])
        p = t + d_world * np.where(missed, np.float32(0.0), hit["t_hit"])[:, None]
        return t, d_world, d_norm, hit, missed, p

    def _labels(self, gid: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Class ids of the ray hits: the terrain's type at the texel hit, rock, else background."""
        label = np.full(len(gid), self.background_id, np.uint8)
        m = gid == self.gid_terrain
        i, j, inside = self._texel(p[m, :2])
        label[m] = np.where(inside, self.class_ids[self.terrain[i, j]], self.background_id)
        label[gid == self.gid_rocks] = self.rock_id
        return label

    def label_view(self, camera: PinholeCamera, T_world_camera: np.ndarray) -> np.ndarray:
        """(H, W) uint8 class ids of the view of ``camera`` at ``T_world_camera``: the labels of :meth:`render`,
        without the textures and the shading (cheap)."""
        _, _, _, hit, _, p = self._cast_view(camera, T_world_camera)
        return self._labels(hit["geometry_ids"], p).reshape(camera.height, camera.width)

    def render(self, camera: PinholeCamera, T_world_camera: np.ndarray, shadows: bool = True) -> Render:
        """Render the view of ``camera`` at pose ``T_world_camera`` (camera-to-world)."""
        H, W = camera.height, camera.width
        t, d_world, d_norm, hit, missed, p = self._cast_view(camera, T_world_camera)
        t_hit = hit["t_hit"]
        gid = hit["geometry_ids"]
        prim = hit["primitive_ids"]
        normal = hit["primitive_normals"]
        n_px = H * W

        albedo = np.zeros((n_px, 3), np.float32)
        label = self._labels(gid, p)

        # terrain
        m = m_terrain = gid == self.gid_terrain
        shading_normal = None
        if np.any(m):
            xy = p[m, :2]
            u = (xy[:, 0] / TEXEL - 0.5).astype(np.float32)
            v = (xy[:, 1] / TEXEL - 0.5).astype(np.float32)
            a = _sample(self.albedo, u, v, cv2.BORDER_REPLICATE)
            s = _sample(self.slope, u, v, cv2.BORDER_REPLICATE)
            _, _, inside = self._texel(xy)
            floor_like = ~inside  # the skirt at the yard's edge looks like the hall floor
            a[floor_like] = self.hall_colors[0]
            albedo[m] = a
            nm = normal[m].copy()
            nm[:, 0] -= s[:, 0] * inside
            nm[:, 1] -= s[:, 1] * inside
            shading_normal = nm / np.linalg.norm(nm, axis=1, keepdims=True)

        # rocks
        m = gid == self.gid_rocks
        if np.any(m):
            pr = p[m]
            rock = self.rock_face_rock[prim[m]]
            tu = ((pr[:, 0] + 0.7 * pr[:, 1]) * 200.0 % 256).astype(np.float32)
            tv = ((pr[:, 2] + 0.3 * pr[:, 1]) * 200.0 % 256).astype(np.float32)
            tex = _sample(self.rock_tile, tu, tv, cv2.BORDER_WRAP)
            albedo[m] = self.rock_tints[rock] * (0.6 + 0.8 * tex[:, None])
            tri = self.rock_faces[prim[m]]
            uv = hit["primitive_uvs"][m]
            vn = self.rock_vertex_normals
            nr = (vn[tri[:, 0]] * (1 - uv[:, :1] - uv[:, 1:]) + vn[tri[:, 1]] * uv[:, :1] + vn[tri[:, 2]] * uv[:, 1:])
            normal[m] = nr / np.linalg.norm(nr, axis=1, keepdims=True)

        # the depth sensor sees the geometric surface; shading sees the fine relief of the terrain too
        geometric = normal
        normal = normal.copy()
        if shading_normal is not None:
            normal[m_terrain] = shading_normal

        # hall
        m = gid == self.gid_hall
        if np.any(m):
            ph = p[m]
            kind = self.hall_face_kind[prim[m]]
            tu = ((ph[:, 0] + ph[:, 1]) * 100.0 % 512).astype(np.float32)
            tv = ((ph[:, 2] * 100.0 + ph[:, 1] * 37.0) % 512).astype(np.float32)
            fl = kind == 0
            tv[fl] = (ph[fl, 1] * 100.0 % 512).astype(np.float32)
            tu[fl] = (ph[fl, 0] * 100.0 % 512).astype(np.float32)
            tex = _sample(self.hall_tile, tu, tv, cv2.BORDER_WRAP)
            col = self.hall_colors[kind] * tex[:, None]
            # floor tiles: dark joints every 0.5 m
            joint = fl & ((np.abs((ph[:, 0] + 0.25) % 0.5 - 0.25) < 0.006) | (np.abs((ph[:, 1] + 0.25) % 0.5 - 0.25)
                                                                                 < 0.006))
            col[joint] *= 0.6
            albedo[m] = col

        # shading: Lambertian, ambient, cast shadows (computed on every third pixel and row, then interpolated)
        facing = np.einsum("ij,ij->i", normal, d_world) < 0
        normal[~facing] *= -1.0  # shade the side the camera sees
        geometric[~facing] *= -1.0
        ndotl = np.clip(normal @ self.light_dir.astype(np.float32), 0.0, 1.0)
        lit = np.ones(n_px, np.float32)
        if shadows:
            hs = np.zeros((H, W), bool)
            hs[::3, ::3] = True
            sel = hs.ravel() & ~missed & (ndotl > 0)
            if np.any(sel):
                o = p[sel] + normal[sel] * 0.004
                sh = self.raycast(o, np.broadcast_to(self.light_dir.astype(np.float32), o.shape))
                occluded = np.isfinite(sh["t_hit"]) & (sh["geometry_ids"] != self.gid_hall)
                small = np.ones((H, W), np.float32)
                small[hs & (sel.reshape(H, W))] = np.where(occluded, 0.0, 1.0)
                small = small[::3, ::3]
                lit = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR).ravel()
        shade = self.ambient + (1.0 - self.ambient) * ndotl * lit
        color = albedo * (self.brightness * shade)[:, None] * self.light_color[None, :]
        with np.errstate(invalid="ignore"):
            # the depth sensor sees the geometric surface: incidence from the mesh normals, not the fine relief
            cosang = np.abs(np.einsum("ij,ij->i", geometric, d_world)) / d_norm
        incidence = np.arccos(np.clip(cosang, 0.0, 1.0)).astype(np.float32)
        depth = np.where(missed, np.inf, t_hit).astype(np.float32)
        return Render(
            color=np.clip(color, 0, 1).reshape(H, W, 3).astype(np.float32),
            depth=depth.reshape(H, W),
            label=label.reshape(H, W),
            incidence=incidence.reshape(H, W),
        )
