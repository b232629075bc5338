"""The yard's materials: per-class procedural albedo textures (sand ripples, stones, gravel, bedrock slabs),
the same in every trial.

A part of :class:`ctem.synth.yard.Yard` (a mixin: the yard's state lives on the yard)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ctem.synth.noise import fbm, smooth_noise, white
from ctem.synth.terrain import BEDROCK, GRAVEL, SOIL, STONY, TEXEL

# materials: linear albedo (the camera applies its gamma), the same in every trial
SAND = (0.50, 0.38, 0.25)
STONES = ((0.24, 0.21, 0.18), (0.32, 0.28, 0.24), (0.18, 0.16, 0.14), (0.40, 0.34, 0.27), (0.28, 0.26, 0.25))
GRAVEL_BED = (0.16, 0.145, 0.13)
GRAVEL_STONES = ((0.36, 0.34, 0.31), (0.27, 0.25, 0.23), (0.46, 0.42, 0.36), (0.22, 0.20, 0.18), (0.32, 0.28, 0.24),
                 (0.45, 0.36, 0.25))
BEDROCK_RGB = (0.30, 0.245, 0.20)  # the rocks are of the same stone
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


class Materials:
    """The yard's materials: per-class procedural albedo textures (sand ripples, stones, gravel, bedrock slabs),"""

    # ------------------------------------------------------------------------------------------
    # textures: albedo (th, tw, 3) and detail height gradients for shading
    @property
    def albedo(self) -> np.ndarray:
        """(th, tw, 3) float32 albedo of the yard's surface (made on first use)."""
        if self._albedo is None:
            self._make_textures()
        return self._albedo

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
