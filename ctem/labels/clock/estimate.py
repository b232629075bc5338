"""The offset search: the consistency of nearby depth frames as a function of the clock offset (a fixed set of
sampled points moved between frame pairs), maximised over a coarse then a fine grid, with a jackknife for its
standard error."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.geometry.se3 import invert
from ctem.geometry.trajectory import PoseTrajectory
from ctem.io.recording import Recording
from ctem.labels.clock.params import ClockOffsetParams
from ctem.labels.clock.smoothing import smooth_mocap

MIN_TAU, MAX_TAU, START_TAU = 0.002, 0.05, 0.01
"""Bounds and start of the kernel scale tau (relative depth residual)."""
JACKKNIFE_GROUPS = 20
"""Contiguous blocks of frames left out one at a time for the standard error."""
MIN_SUPPORT = 500
"""Least number of sampled points in view at every coarse offset."""
WEAK = 0.01
"""s: a 95 % half-width beyond this says the motion hardly constrains the offset."""


@dataclass
class ClockOffsetEstimate:
    """Result of :func:`estimate_clock_offset`; offsets in seconds, mocap time = camera time + offset."""

    offset: float
    stderr: float
    consistency: float
    consistency_at_stored: float
    consistency_at_zero: float | None  # None when some frames have no mocap at offset 0
    stored_offset: float
    search: tuple[float, float]
    at_edge: bool
    tau: float
    frames: list[int]
    n_pairs: int
    n_points: int
    grid: np.ndarray = field(repr=False)  # (G,) coarse offsets
    grid_scores: np.ndarray = field(repr=False)  # (G,) consistency
    fine: np.ndarray = field(repr=False)  # (F,) fine offsets
    fine_scores: np.ndarray = field(repr=False)  # (F,)
    jackknife: np.ndarray = field(repr=False)  # (B,) leave-one-block-out offsets

    @property
    def interval95(self) -> tuple[float, float]:
        return self.offset - 1.96 * self.stderr, self.offset + 1.96 * self.stderr

    def to_json(self, trial: str = "", recording: str = "", stored: bool = False) -> dict[str, Any]:
        lo, hi = self.interval95
        return {
            "version": 1,
            "trial": trial,
            "recording": recording,
            "offset_s": self.offset,
            "stderr_s": self.stderr,
            "interval95_s": [lo, hi],
            "consistency": self.consistency,
            "consistency_at_stored": self.consistency_at_stored,
            "consistency_at_zero": self.consistency_at_zero,
            "previous_offset_s": self.stored_offset,
            "stored": stored,
            "search_s": list(self.search),
            "at_edge": self.at_edge,
            "tau": self.tau,
            "frames": self.frames,
            "pairs": self.n_pairs,
            "points": self.n_points,
            "curve": {"offset_s": self.grid.tolist(), "consistency": self.grid_scores.tolist()},
            "fine_curve": {"offset_s": self.fine.tolist(), "consistency": self.fine_scores.tolist()},
            "jackknife_s": self.jackknife.tolist(),
        }


def covered(traj: PoseTrajectory, t: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(n,) bool: [t + lo, t + hi] lies inside the coverage and crosses no gap longer than max_gap."""
    s = traj.stamps
    ok = (t + lo >= s[0]) & (t + hi <= s[-1])
    gaps = np.diff(s) > traj.max_gap
    if np.any(gaps):
        cum = np.concatenate([[0], np.cumsum(gaps)])
        a = np.clip(np.searchsorted(s, t + lo, side="right") - 1, 0, len(s) - 1)
        b = np.clip(np.searchsorted(s, t + hi, side="left"), 0, len(s) - 1)
        ok &= cum[b] == cum[a]
    return ok


def uncovered_cause(traj: PoseTrajectory, t: np.ndarray, lo: float, hi: float) -> str:
    """Why fewer than three frames are :func:`covered` over [t + lo, t + hi]: how many reach beyond the pose
    coverage, how many cross a pose gap longer than the trajectory's ``max_gap``."""
    ok = covered(traj, t, lo, hi)
    inside = (t + lo >= traj.start) & (t + hi <= traj.end)
    out = int(np.sum(~inside))
    gaps = int(np.sum(inside & ~ok))
    parts = [f"only {int(ok.sum())} of {len(t)} frames have poses over the whole search window [{lo:+.3f}, {hi:+.3f}] "
             "s around their stamps"]
    if out:
        parts.append(f"{out} reach beyond the pose coverage [{traj.start:.3f}, {traj.end:.3f}] s (frame stamps "
                     f"{t[0]:.3f} to {t[-1]:.3f} s: do the clocks share an epoch? set the recording's clock offset "
                     "near the truth, or search less)")
    if gaps:
        big = np.diff(traj.stamps)
        parts.append(f"{gaps} cross a pose gap longer than max_gap {traj.max_gap:.3f} s (the longest gap is "
                     f"{float(big.max()):.3f} s)")
    return "; ".join(parts)


class _Problem:
    """Sampled points, frame pairs and depth maps of one recording, scored for any clock offset."""

    def __init__(self, rec: Recording, frames: np.ndarray, traj: PoseTrajectory, max_dt: float, points: int,
                 max_pairs: int, seed: int) -> None:
        self.rec, self.frames, self.traj = rec, frames, traj
        self.camera = rec.camera
        self.T_bc = rec.info.T_body_camera
        self.stamps = rec.stamps[frames]
        rng = np.random.default_rng(seed)
        n = len(frames)
        self.depth = np.zeros((n, rec.shape[0], rec.shape[1]), np.float32)
        pts = []
        for k, f in enumerate(frames):
            d = rec.depth(int(f))
            self.depth[k] = d
            v, u = np.nonzero(d > 0)
            if len(u) == 0:
                pts.append(np.zeros((0, 3)))
                continue
            sel = np.sort(rng.choice(len(u), min(points, len(u)), replace=False))
            uv = np.stack([u[sel], v[sel]], -1).astype(np.float64)
            pts.append(self.camera.backproject(uv, d[v[sel], u[sel]]))
        pairs = [(i, j) for i in range(n) for j in range(n)
                 if i != j and abs(self.stamps[j] - self.stamps[i]) <= max_dt and len(pts[i])]
        if len(pairs) > max_pairs:
            keep = np.unique(np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int))
            pairs = [pairs[k] for k in keep]
        if not pairs:
            raise CtemError(f"{rec.path}: no pair of frames within {max_dt} s of each other with valid depth; "
                            "cannot estimate the clock offset (a larger max_dt?)")
        self._flat = self.depth.ravel()
        counts = np.array([len(pts[i]) for i, _ in pairs])
        self._set(np.asarray(pairs, int), np.concatenate([pts[i] for i, _ in pairs]).astype(np.float32),
                  np.repeat(np.arange(len(pairs)), counts))

    def _set(self, pairs: np.ndarray, points: np.ndarray, pair_of_point: np.ndarray) -> None:
        """Install (P, 2) pairs, (K, 3) points of their first frame and (K,) sorted pair index per point."""
        counts = np.bincount(pair_of_point, minlength=len(pairs))
        used = counts > 0
        remap = np.cumsum(used) - 1
        self.pairs = pairs[used]  # (P, 2) positions in `frames`
        self.counts = counts[used]
        self.pair_of_point = remap[pair_of_point]
        ends = np.cumsum(self.counts)
        self.slices = list(zip((ends - self.counts).tolist(), ends.tolist(), strict=True))
        self.points = points  # (K, 3) in the pair's first frame
        self._moved = np.empty_like(points)
        H, W = self.depth.shape[1:]
        self._base = self.pairs[self.pair_of_point, 1].astype(np.int64) * (H * W)  # start of frame j's depth

    def restrict(self, keep: np.ndarray) -> None:
        """Keep only the points where ``keep`` (K,) is true (pairs left without points are dropped)."""
        self._set(self.pairs, self.points[keep], self.pair_of_point[keep])

    @property
    def n_points(self) -> int:
        return len(self.points)

    def residuals(self, offset: float) -> tuple[np.ndarray, np.ndarray]:
        """(K,) relative depth residuals and (K,) bool valid, for clock offset ``offset``."""
        T_wc = self.traj.interpolate(self.stamps + offset) @ self.T_bc
        T_ji = (invert(T_wc[self.pairs[:, 1]]) @ T_wc[self.pairs[:, 0]]).astype(np.float32)  # frame i -> j
        p = self._moved
        for k, (a, b) in enumerate(self.slices):
            np.matmul(self.points[a:b], T_ji[k, :3, :3].T, out=p[a:b])
            p[a:b] += T_ji[k, :3, 3]
        z = p[:, 2]
        cam = self.camera
        H, W = self.depth.shape[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / z
            u = p[:, 0] * inv * np.float32(cam.fx) + np.float32(cam.cx)
            v = p[:, 1] * inv * np.float32(cam.fy) + np.float32(cam.cy)
            ok = (z > 1e-6) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
        u = np.where(ok, u, np.float32(0))
        v = np.where(ok, v, np.float32(0))
        u0 = np.minimum(u.astype(np.int64), W - 2)
        v0 = np.minimum(v.astype(np.int64), H - 2)
        a = u - u0
        b = v - v0
        idx = self._base + v0 * W + u0
        D = self._flat
        d00, d01, d10, d11 = D[idx], D[idx + 1], D[idx + W], D[idx + W + 1]
        ok &= (d00 > 0) & (d01 > 0) & (d10 > 0) & (d11 > 0)
        top = d00 + a * (d01 - d00)
        zj = top + b * (d10 + a * (d11 - d10) - top)
        zj = np.where(ok, zj, np.float32(1))
        r = np.where(ok, (z - zj) / zj, np.float32(0))
        return r, ok

    @staticmethod
    def kernel(r: np.ndarray, ok: np.ndarray, tau: float) -> np.ndarray:
        """(K,) Geman-McClure consistency 1 - r^2 / (r^2 + tau^2) = tau^2 / (r^2 + tau^2); 0 where not ok."""
        t2 = np.float32(tau * tau)
        return np.where(ok, t2 / (r * r + t2), np.float32(0))

    def per_pair(self, values: np.ndarray) -> np.ndarray:
        """(K,) per-point values -> (P,) mean per pair."""
        return np.bincount(self.pair_of_point, weights=values, minlength=len(self.pairs)) / self.counts

    def pair_scores(self, offset: float, tau: float) -> np.ndarray:
        """(P,) mean consistency of every pair's points at ``offset``."""
        return self.per_pair(self.kernel(*self.residuals(offset), tau))

    def score(self, pair_scores: np.ndarray, weights: np.ndarray | None = None) -> float:
        w = self.counts if weights is None else self.counts * weights
        return float(np.sum(pair_scores * w) / np.sum(w))

    def scale(self, offset: float) -> float:
        r, ok = self.residuals(offset)
        r = np.abs(r[ok])
        r = r[r < MAX_TAU]
        if r.size < 100:
            return START_TAU
        return float(np.clip(1.4826 * np.median(r), MIN_TAU, MAX_TAU))


def peak(x: np.ndarray, y: np.ndarray) -> float:
    """Location of the maximum of y(x) on a uniform grid, refined by a parabola through its neighbours."""
    k = int(np.argmax(y))
    if k == 0 or k == len(y) - 1:
        return float(x[k])
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    den = y0 - 2 * y1 + y2
    shift = 0.0 if den >= 0 else 0.5 * (y0 - y2) / den
    return float(x[k] + np.clip(shift, -0.5, 0.5) * (x[1] - x[0]))


def estimate_clock_offset(rec: Recording, *, params: ClockOffsetParams | None = None) -> ClockOffsetEstimate:
    """Estimate the clock offset of ``rec`` (s; mocap = camera + offset) within ``stored +- params.search``
    (``params``: default :class:`ClockOffsetParams`)."""
    params = params or ClockOffsetParams()
    search, max_dt, points, max_pairs, max_frames, smooth, seed = (
        params.search, params.max_dt, params.points, params.max_pairs, params.max_frames, params.smooth, params.seed)
    stored = float(rec.info.clock_offset)
    lo, hi = stored - search, stored + search
    # the window only: a recording whose clocks differ by a large stored offset has no poses at offset 0 (the
    # consistency there is then None)
    reach = [(float(t) + lo - 0.5, float(t) + hi + 0.5) for t in rec.stamps]
    gap = rec.trajectory().max_gap  # the recording's allowed pose gap (by default the stream's rule)
    poses = smooth_mocap(rec.mocap_stamps, rec.mocap_poses, gap, needed=reach) if smooth else rec.mocap_poses
    traj = PoseTrajectory(rec.mocap_stamps, poses, max_gap=gap, name=f"{rec.path}: /mocap")
    usable = np.flatnonzero(covered(traj, rec.stamps, lo, hi))
    if len(usable) < 3:
        raise CtemError(f"{rec.path}: {uncovered_cause(traj, rec.stamps, lo, hi)}; cannot estimate the clock offset")
    if len(usable) > max_frames:
        usable = usable[np.unique(np.linspace(0, len(usable) - 1, max_frames).round().astype(int))]
    prob = _Problem(rec, usable, traj, max_dt, points, max_pairs, seed)

    step = search / 20.0
    grid = np.linspace(lo, hi, 41)
    # coarse pass; only points that land on valid depth at every grid offset are scored (a fixed support:
    # otherwise offsets that keep more points in view would be preferred for that alone)
    support = np.ones(prob.n_points, bool)
    kernels = []
    for d in grid:
        r, ok = prob.residuals(d)
        support &= ok
        kernels.append(prob.kernel(r, ok, START_TAU))
    if support.sum() < MIN_SUPPORT:
        raise CtemError(f"{rec.path}: only {int(support.sum())} sampled points stay in view with valid depth over "
                        f"the whole search window; cannot estimate the clock offset (a smaller search or max_dt?)")
    coarse = np.array([float(np.mean(k[support])) for k in kernels])
    del kernels
    prob.restrict(support)
    best = float(grid[int(np.argmax(coarse))])
    tau = prob.scale(best)
    fine = best + np.linspace(-2 * step, 2 * step, 41)
    fine = fine[(fine >= lo - 1e-12) & (fine <= hi + 1e-12)]
    per_pair = np.array([prob.pair_scores(d, tau) for d in fine])  # (F, P)
    fine_scores = np.array([prob.score(s) for s in per_pair])
    offset = peak(fine, fine_scores)

    # delete-a-group jackknife over contiguous blocks of frames
    n = len(usable)
    groups = min(n, JACKKNIFE_GROUPS)
    block = np.minimum((np.arange(n) * groups) // n, groups - 1)
    estimates = []
    for g in range(groups):
        keep = ((block[prob.pairs[:, 0]] != g) & (block[prob.pairs[:, 1]] != g)).astype(np.float64)
        if keep.sum() == 0:
            continue
        curve = np.array([prob.score(s, keep) for s in per_pair])
        estimates.append(peak(fine, curve))
    jack = np.asarray(estimates)
    m = len(jack)
    stderr = float(np.sqrt((m - 1) / m * np.sum((jack - jack.mean()) ** 2))) if m > 1 else float(search)

    def at(d: float) -> float | None:
        if not np.all(covered(traj, prob.stamps, d, d)):
            return None  # some frames have no mocap at this offset
        return prob.score(prob.pair_scores(d, tau))

    edge = offset <= lo + step or offset >= hi - step
    return ClockOffsetEstimate(
        offset=offset, stderr=stderr, consistency=float(at(offset)), consistency_at_stored=float(at(stored)),
        consistency_at_zero=at(0.0), stored_offset=stored, search=(lo, hi), at_edge=bool(edge), tau=tau,
        frames=[int(f) for f in usable], n_pairs=len(prob.pairs), n_points=prob.n_points, grid=grid,
        grid_scores=coarse, fine=fine, fine_scores=fine_scores, jackknife=jack,
    )


def describe(est: ClockOffsetEstimate) -> str:
    """One line for people."""
    lo, hi = est.interval95
    text = (f"clock offset {est.offset * 1e3:+.1f} ms +- {est.stderr * 1e3:.1f} ms (95 % {lo * 1e3:+.1f} to "
            f"{hi * 1e3:+.1f} ms); consistency {est.consistency:.4f} (stored offset {est.stored_offset * 1e3:+.1f} ms: "
            f"{est.consistency_at_stored:.4f})")
    if est.at_edge:
        text += "; the peak is at the edge of the search window: the true offset may lie outside (widen the search)"
    return text


__all__ = ["JACKKNIFE_GROUPS", "MAX_TAU", "MIN_SUPPORT", "MIN_TAU", "START_TAU", "WEAK", "ClockOffsetEstimate",
           "covered", "describe", "estimate_clock_offset", "peak", "uncovered_cause"]
