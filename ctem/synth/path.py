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
SAFE_MARGIN = 0.60  # m the body origin keeps from the yard's edge: the driving wheels stay 0.35 m inside it
TURN_RADIUS = 0.70  # m: the tightest turn the rover drives (a curvature bound, whatever its speed)
WANDER_RATE = 0.06  # rad/s, std of the smooth wandering turn
STEER_RATE = 0.15  # rad/s of the gentle steering towards the yard's middle near its edge
EDGE_AHEAD = (1.5, 4.0)  # m from the body origin to the yard's edge along the heading at the start (default)


def turning_circles(xy: np.ndarray, yaw: float, bounds: tuple[float, float, float, float],
                    margin: float = SAFE_MARGIN, radius: float = TURN_RADIUS) -> list[tuple[float, float]]:
    """The turning circles (sign +1: to the left, -1: to the right) of the tightest turn at pose (``xy``, ``yaw``)
    that lie inside ``bounds`` shrunk by ``margin``, as (sign, slack): slack is the circle's least distance to that
    rectangle (>= 0). Empty when neither fits: the rover could not avoid leaving the rectangle."""
    x0, x1, y0, y1 = bounds
    out = []
    for sign in (1.0, -1.0):
        cx = xy[0] - sign * radius * np.sin(yaw)
        cy = xy[1] + sign * radius * np.cos(yaw)
        slack = min(cx - (x0 + margin), (x1 - margin) - cx, cy - (y0 + margin), (y1 - margin) - cy) - radius
        if slack >= -1e-9:  # float round-off along an exact arc
            out.append((sign, float(slack)))
    return out


def _arc(xy: np.ndarray, yaw: float, curvature: float, ds: float) -> tuple[np.ndarray, float]:
    """Drive ``ds`` metres at constant ``curvature`` (exactly along the arc: the turning circle stays put)."""
    if abs(curvature) * ds < 1e-9:
        return xy + ds * np.array([np.cos(yaw), np.sin(yaw)]), yaw
    new_yaw = yaw + curvature * ds
    step = np.array([np.sin(new_yaw) - np.sin(yaw), np.cos(yaw) - np.cos(new_yaw)]) / curvature
    return xy + step, new_yaw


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
        margin: float = SAFE_MARGIN,
        dt: float = 0.01,
        pad: float = 1.0,
        edge_ahead: tuple[float, float] = EDGE_AHEAD,
    ) -> RoverPath:
        """A random smooth drive of ``duration`` seconds (plus ``pad`` before and after) inside ``bounds``.

        The rover starts facing a random edge of the yard obliquely, ``edge_ahead`` metres from it along its
        heading (or nearer, where the yard is not so deep; farther, where it could not turn away in time), so that
        the camera sees past the yard at first, and wanders at 0.05-0.2 m/s. It never leaves
        ``bounds`` shrunk by ``margin``, however long it drives: it turns no tighter than ``TURN_RADIUS`` and
        keeps, at every step, a turning circle of that radius inside the shrunk rectangle; where the wandering
        would lose the last such circle it follows the circle instead (a circle of fixed centre: exact on the
        arc), until it may wander again. Raises ValueError for a rectangle too small to turn in.
        """
        x0, x1, y0, y1 = bounds
        if min(x1 - x0, y1 - y0) - 2 * margin < 4 * TURN_RADIUS:  # a circle on either side of the middle
            raise ValueError(f"bounds {bounds} shrunk by {margin} m are too small to turn in ({TURN_RADIUS} m)")
        n = int(np.ceil((duration + 2 * pad) / dt)) + 1
        times = np.arange(n) * dt - pad
        lo, hi = SPEED_RANGE
        speed = (lo + hi) / 2 + (hi - lo) / 2 * np.tanh(smooth_noise(rng, (1, n), max(2, duration / 8))[0])
        turn = WANDER_RATE * smooth_noise(rng, (1, n), max(2, duration / 6))[0]  # rad/s: a gently wandering drive
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        # the start: facing a random edge obliquely, its heading meeting the edge edge_ahead metres ahead
        edge = int(rng.integers(4))
        along = rng.uniform(0.3, 0.7)
        oblique = rng.choice([-1, 1]) * rng.uniform(0.3, 1.0)
        ahead = rng.uniform(*edge_ahead)
        inward = [np.pi / 2, -np.pi / 2, 0.0, np.pi][edge]  # the direction away from the edge
        yaw = inward + np.pi + oblique
        hit = [np.array([x0 + along * (x1 - x0), y0]), np.array([x0 + along * (x1 - x0), y1]),
               np.array([x0, y0 + along * (y1 - y0)]), np.array([x1, y0 + along * (y1 - y0)])][edge]
        fwd = np.array([np.cos(yaw), np.sin(yaw)])
        lo, hi = np.array([x0, y0]) + margin + 0.05, np.array([x1, y1]) - margin - 0.05
        dist = np.arange(ahead, 0.0, -0.02)
        inside = np.all((hit - dist[:, None] * fwd >= lo) & (hit - dist[:, None] * fwd <= hi), axis=1)
        pos = hit - dist[np.argmax(inside)] * fwd if np.any(inside) else centre.copy()  # the farthest that fits
        for _ in range(400):  # too close to turn away in time: back off along the heading
            if turning_circles(pos, yaw, bounds, margin):
                break
            pos = pos - 0.02 * fwd
        else:
            pos = centre.copy()
        xy = np.zeros((n, 2))
        yaws = np.zeros(n)
        k_max = 1.0 / TURN_RADIUS
        for k in range(n):
            xy[k], yaws[k] = pos, yaw
            v = speed[k]
            # steer gently back towards the middle when close to the edge
            near = min(pos[0] - x0, x1 - pos[0], pos[1] - y0, y1 - pos[1])
            rate = turn[k]
            if near < margin + 1.6:
                want = np.arctan2(*(centre - pos)[::-1])
                err = (want - yaw + np.pi) % (2 * np.pi) - np.pi
                rate += np.clip(err, -STEER_RATE, STEER_RATE) * min(1.0, (margin + 1.6 - near) / 1.0)
            curvature = float(np.clip(rate / v, -k_max, k_max))
            new_pos, new_yaw = _arc(pos, yaw, curvature, v * dt)
            room = min(new_pos[0] - x0, x1 - new_pos[0], new_pos[1] - y0, y1 - new_pos[1]) - margin
            if room < 2 * TURN_RADIUS and not turning_circles(new_pos, new_yaw, bounds, margin):
                # the wandering would lose the last turning circle inside: follow the roomier one now
                circles = turning_circles(pos, yaw, bounds, margin)
                sign = max(circles, key=lambda c: c[1])[0]
                new_pos, new_yaw = _arc(pos, yaw, sign * k_max, v * dt)
            pos, yaw = new_pos, new_yaw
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
