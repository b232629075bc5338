"""The rover and its path through the yard.

Body frame: x forward, y left, z up; origin on the ground midway between the two driving wheels. The
body follows the terrain: its height is the mean ground height under the wheels, roll and pitch come from
the height differences across the track and along the wheelbase.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.geometry.se3 import make
from ctem.synth.noise import smooth_noise

TRACK = 0.50  # m between the driving wheels' contact points
WHEELBASE = 0.60  # m from the driving axle to the follower wheel (behind)
SPEED_RANGE = (0.05, 0.20)  # m/s
MAX_YAW_RATE = 0.15  # rad/s of steering away from the yard's edge


@dataclass
class RoverPath:
    """A smooth path sampled densely: ``times`` (n,), ``xy`` (n, 2), ``yaw`` (n,)."""

    times: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    height_at: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def t_start(self) -> float:
        return float(self.times[0])

    @property
    def t_end(self) -> float:
        return float(self.times[-1])

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        duration: float,
        bounds: tuple[float, float, float, float] = (0.0, 8.0, 0.0, 6.0),
        margin: float = 1.0,
        dt: float = 0.01,
        pad: float = 1.0,
    ) -> RoverPath:
        """A random smooth drive of ``duration`` seconds (plus ``pad`` before and after) inside ``bounds``."""
        x0, x1, y0, y1 = bounds
        n = int(np.ceil((duration + 2 * pad) / dt)) + 1
        times = np.arange(n) * dt - pad
        lo, hi = SPEED_RANGE
        speed = (lo + hi) / 2 + (hi - lo) / 2 * np.tanh(smooth_noise(rng, (1, n), max(2, duration / 8))[0])
        turn = 0.06 * smooth_noise(rng, (1, n), max(2, duration / 6))[0]  # rad/s: a gently wandering drive
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        # start 2.4-3.2 m from a random edge of the yard, facing it obliquely, so that the hall is in view before the
        # rover turns away along the edge
        edge = int(rng.integers(4))
        d = rng.uniform(2.4, 3.2)
        along = rng.uniform(0.25, 0.75)
        pos = [np.array([x0 + along * (x1 - x0), y0 + d]), np.array([x0 + along * (x1 - x0), y1 - d]),
               np.array([x0 + d, y0 + along * (y1 - y0)]), np.array([x1 - d, y0 + along * (y1 - y0)])][edge]
        yaw = [-np.pi / 2, np.pi / 2, np.pi, 0.0][edge] + rng.choice([-1, 1]) * rng.uniform(0.5, 1.3)
        xy = np.zeros((n, 2))
        yaws = np.zeros(n)
        for k in range(n):
            xy[k], yaws[k] = pos, yaw
            # steer back towards the centre when close to the edge, at most MAX_YAW_RATE
            near = min(pos[0] - x0, x1 - pos[0], pos[1] - y0, y1 - pos[1])
            steer = 0.0
            if near < margin + 1.2:
                want = np.arctan2(*(centre - pos)[::-1])
                err = (want - yaw + np.pi) % (2 * np.pi) - np.pi
                steer = np.clip(1.0 * err, -MAX_YAW_RATE, MAX_YAW_RATE) * min(1.0, (margin + 1.2 - near) / 1.0)
            yaw += (turn[k] + steer) * dt
            pos = pos + speed[k] * dt * np.array([np.cos(yaw), np.sin(yaw)])
        return cls(times, xy, np.unwrap(yaws))

    # --------------------------------------------------------------------------------------------
    def _interp(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, np.float64))
        if np.any(t < self.t_start - 1e-9) or np.any(t > self.t_end + 1e-9):
            raise ValueError(f"path time outside [{self.t_start}, {self.t_end}]")
        xy = np.stack([np.interp(t, self.times, self.xy[:, k]) for k in range(2)], -1)
        yaw = np.interp(t, self.times, self.yaw)
        return xy, yaw

    def wheel_points(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """World xy (n, 2) of the left and right driving wheels' contacts and the rear follower wheel."""
        xy, yaw = self._interp(t)
        fwd = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        left = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
        return {
            "left": xy + left * TRACK / 2,
            "right": xy - left * TRACK / 2,
            "rear": xy - fwd * WHEELBASE,
        }

    def pose(self, t: np.ndarray) -> np.ndarray:
        """(n,) times -> (n, 4, 4) body-to-world poses ``T_world_body`` following the terrain."""
        xy, yaw = self._interp(t)
        if self.height_at is None:
            z = np.zeros(len(xy))
            roll = pitch = np.zeros(len(xy))
        else:
            w = self.wheel_points(t)
            zl, zr, zb = (self.height_at(w[k]) for k in ("left", "right", "rear"))
            z = 0.5 * (zl + zr)
            roll = np.arctan2(zl - zr, TRACK)  # left wheel higher: positive roll about x (forward)
            pitch = np.arctan2(zb - z, WHEELBASE)  # rear higher: nose down, positive pitch about y (left)
        R = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_matrix()
        return make(R, np.concatenate([xy, z[:, None]], -1))

    def velocity(self, t: np.ndarray, h: float = 0.01) -> np.ndarray:
        """(n,) times -> (n, 3) world velocity of the body origin (central differences)."""
        t = np.atleast_1d(np.asarray(t, np.float64))
        ta = np.clip(t - h, self.t_start, self.t_end)
        tb = np.clip(t + h, self.t_start, self.t_end)
        pa, pb = self.pose(ta)[:, :3, 3], self.pose(tb)[:, :3, 3]
        return (pb - pa) / (tb - ta)[:, None]
