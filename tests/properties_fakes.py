"""Small fakes of the synthetic yard and path interfaces (``class_at``, ``patch_at``, ``pose``) for the
terrain-property tests."""

from __future__ import annotations

import numpy as np

from ctem.geometry.se3 import make


class CheckerYard:
    """Square patches of ``cell`` metres; patch (i, j) has class ``pattern[(i * 3 + j * 5) % len(pattern)]``."""

    def __init__(self, cell: float = 0.4, pattern=(0, 1, 2, 0, 3, 1, 2), bad_x: float | None = None,
                 bad_class: int = 5):
        self.cell = cell
        self.pattern = np.asarray(pattern)
        self.bad_x = bad_x
        self.bad_class = bad_class

    def _ij(self, xy):
        xy = np.asarray(xy, np.float64)
        return np.floor(xy[:, 0] / self.cell).astype(int), np.floor(xy[:, 1] / self.cell).astype(int)

    def patch_at(self, xy):
        i, j = self._ij(xy)
        return (i + 1000) * 2000 + (j + 1000)

    def class_at(self, xy):
        i, j = self._ij(xy)
        c = self.pattern[(i * 3 + j * 5) % len(self.pattern)]
        if self.bad_x is not None:
            c = np.where(np.asarray(xy)[:, 0] > self.bad_x, self.bad_class, c)
        return c.astype(np.uint8)

    def height_at(self, xy):
        return np.zeros(len(xy))


class WavyPath:
    """Drive along x at ``speed`` m/s weaving in y; flat ground."""

    def __init__(self, duration: float = 20.0, speed: float = 0.15, y0: float = 1.0, weave: float = 0.6,
                 period: float = 12.0, start_ramp: float = 0.0):
        self.t_start, self.t_end = 0.0, duration
        self.speed, self.y0, self.weave, self.period, self.ramp = speed, y0, weave, period, start_ramp

    def _x(self, t):
        if self.ramp <= 0:
            return self.speed * t
        # accelerate from rest over ``ramp`` seconds, then cruise
        r = self.ramp
        return np.where(t < r, 0.5 * self.speed * t**2 / r, self.speed * (t - r / 2))

    def pose(self, t):
        t = np.atleast_1d(np.asarray(t, np.float64))
        x = self._x(t)
        w = 2 * np.pi / self.period
        y = self.y0 + self.weave * np.sin(w * t)
        dx = np.gradient(x, t) if t.size > 1 else np.full(1, self.speed)
        dx = np.where(dx > 1e-6, dx, self.speed)
        yaw = np.arctan2(self.weave * w * np.cos(w * t), dx)
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.zeros((t.size, 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        return make(R, np.stack([x, y, np.zeros_like(x)], -1))

    def velocity(self, t, h=1e-3):
        t = np.atleast_1d(np.asarray(t, np.float64))
        return (self.pose(t + h)[:, :3, 3] - self.pose(t - h)[:, :3, 3]) / (2 * h)
