"""In-situ estimates of N and phi per wheel sample: contact points and ground speed from the mocap poses,
slip (eq. 10), validity checks, the steady-state filter and the estimator (eq. 6).

Samples that cannot be estimated are skipped and counted under the first reason that applies, in the
order of :data:`SKIP_REASONS` (a documented skip with a count; no NaN reaches an output).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ctem.geometry.trajectory import PoseTrajectory
from ctem.io.wheels import WheelLog
from ctem.properties.params import InSituConfig
from ctem.terramech.estimate import INVALID_REASONS, dominant_invalid, estimate_dominant
from ctem.terramech.steady import STEADY_REASONS, steady_mask, window_slope
from ctem.terramech.wheel import SoilParams

POSE_REASON = "no mocap pose at the stamp"
TURN_REASON = "wheel not turning (|r_s omega| below min_rim_speed: slip undefined)"
BACKWARD_REASON = "not driving forward (ground speed below min_speed)"
AGAINST_REASON = "wheel turning against the direction of travel (slip undefined)"
LOAD_REASON = "no load (F_N <= 0)"
CLASS_REASON = "no frame sees the contact point with a label"
SKIP_REASONS = (
    POSE_REASON,
    TURN_REASON,
    BACKWARD_REASON,
    AGAINST_REASON,
    LOAD_REASON,
    *INVALID_REASONS[1:],
    *STEADY_REASONS,
)


@dataclass
class WheelSamples:
    """One wheel's samples (M,): where and when, the in-situ estimates and which of them are usable.

    ``N`` and ``phi`` (deg) hold estimates where ``ok``; elsewhere they are NaN and must not be used (every
    consumer selects with ``ok``). ``position`` (M, 3) world contact points (zeros where there is no pose).
    """

    wheel: str
    stamp: np.ndarray
    position: np.ndarray
    speed: np.ndarray
    slip: np.ndarray
    N: np.ndarray
    phi: np.ndarray
    ok: np.ndarray
    skipped: dict[str, int] = field(default_factory=dict)
    truth: dict[str, np.ndarray] = field(default_factory=dict)


class Skips:
    """Exclusive skip masks: a sample counts under the first reason added that applies to it."""

    def __init__(self, m: int) -> None:
        self.taken = np.zeros(m, bool)
        self.masks: dict[str, np.ndarray] = {}

    def add(self, reason: str, mask: np.ndarray) -> None:
        new = np.asarray(mask, bool) & ~self.taken
        self.masks[reason] = self.masks.get(reason, np.zeros_like(new)) | new
        self.taken |= new

    def counts(self) -> dict[str, int]:
        return {r: int(v.sum()) for r, v in self.masks.items()}


def pose_coverage(trajectory: PoseTrajectory, t: np.ndarray, max_gap: float) -> np.ndarray:
    """(M,) bool: stamps inside the trajectory's coverage and not inside a gap longer than ``max_gap``."""
    st = trajectory.stamps
    inside = (t >= st[0]) & (t <= st[-1])
    i = np.clip(np.searchsorted(st, t, side="right"), 1, len(st) - 1)
    gap = st[i] - st[i - 1]
    exact = (t == st[i - 1]) | (t == st[i])
    return inside & ((gap <= max_gap) | exact)


def contact_points_world(log: WheelLog, trajectory: PoseTrajectory, max_gap: float = 0.1):
    """World contact points of every wheel: (have_pose (M,) bool, {wheel: (M, 3)}, heading (M, 3))."""
    t = np.asarray(log.stamp, np.float64)
    have = pose_coverage(trajectory, t, max_gap)
    pos = {n: np.zeros((t.size, 3)) for n in log.names}
    heading = np.zeros((t.size, 3))
    if have.any():
        T = trajectory.interpolate(t[have])
        heading[have] = T[:, :3, 0]
        for n in log.names:
            pos[n][have] = T[:, :3, 3] + T[:, :3, :3] @ np.asarray(log.contact_points[n], np.float64)
    return have, pos, heading


def estimate_in_situ(
    log: WheelLog,
    trajectory: PoseTrajectory,
    classes_under: dict[str, np.ndarray] | None = None,
    config: InSituConfig | None = None,
    soil: SoilParams | None = None,
) -> dict[str, WheelSamples]:
    """N and phi per wheel sample of ``log`` (mocap clock), with the skip counts of :data:`SKIP_REASONS`.

    ``classes_under``: wheel -> (M,) class id under the contact point per sample (for the junction test of
    the steady-state filter); without it no junctions are detected.
    """
    cfg = config or InSituConfig()
    w = log.wheel
    t = np.asarray(log.stamp, np.float64)
    m = t.size
    have, pos, heading = contact_points_world(log, trajectory, cfg.max_pose_gap)
    out: dict[str, WheelSamples] = {}
    for name in log.names:
        ch = log.wheels[name]
        p = pos[name]
        vel = np.zeros((m, 3))
        if have.sum() >= 3:
            # the least-squares window never spans samples without a pose: fit on the covered samples only
            for k in range(3):
                vel[have, k] = window_slope(t[have], p[have, k], cfg.speed_window)
        speed = np.einsum("ij,ij->i", vel, heading)
        rim = w.shear_radius * ch.omega
        skips = Skips(m)
        add = skips.add
        add(POSE_REASON, ~have)
        add(TURN_REASON, np.abs(rim) < cfg.min_rim_speed)
        add(BACKWARD_REASON, speed < cfg.min_speed)
        add(AGAINST_REASON, rim < 0)
        add(LOAD_REASON, ~(ch.force_normal > 0))
        slip = np.zeros(m)
        live = ~skips.taken
        slip[live] = np.clip((rim[live] - speed[live]) / rim[live], 0.0, 1.0)
        invalid = dominant_invalid(ch.force_normal, ch.torque, slip, ch.sinkage, w, cfg.min_sinkage)
        for reason in INVALID_REASONS[1:]:
            add(reason, invalid[reason])
        cls = None if classes_under is None else np.asarray(classes_under[name])
        steady = steady_mask(
            t,
            np.where(have, speed, 0.0),
            ch.omega,
            w,
            classes=cls,
            window=cfg.steady_window,
            max_accel=cfg.max_accel,
            junction_margin=cfg.junction_margin,
        )
        for reason in STEADY_REASONS:
            add(reason, steady.masks[reason])
        ok = ~skips.taken
        N = np.full(m, np.nan)
        phi = np.full(m, np.nan)
        if ok.any():
            N[ok], phi[ok] = estimate_dominant(ch.force_normal[ok], ch.torque[ok], slip[ok], ch.sinkage[ok], w, soil)
        out[name] = WheelSamples(
            wheel=name,
            stamp=t,
            position=p,
            speed=speed,
            slip=slip,
            N=N,
            phi=phi,
            ok=ok,
            skipped=skips.counts(),
            truth=dict(ch.truth),
        )
    return out
