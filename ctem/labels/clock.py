"""Estimate the camera-mocap clock offset from depth consistency between nearby frames.

A wrong clock offset moves every camera pose along the trajectory; frames then disagree about the scene.
For a candidate offset ``d`` (mocap time = camera time + d), every frame's pose is
``T_world_body(t + d) @ T_body_camera``. Points of frame *i* (back-projected from its depth) are moved
into frame *j* with those poses and compared with frame *j*'s own depth (bilinear, only where all four
neighbours are valid). The consistency of a candidate is::

    C(d) = mean over all sampled points of  1 - r^2 / (r^2 + tau^2),   r = (z_moved - z_j) / z_j

(a Geman-McClure score in [0, 1]). Only points that land on valid depth at every coarse offset are
scored (a fixed support), so that an offset is not preferred merely for keeping more points in view. The
estimate maximises C over ``[centre - search, centre + search]``, where the centre is the recording's
stored offset: a coarse grid (``search / 20`` steps), then a fine grid (a tenth of that) around the coarse
peak with ``tau`` re-estimated from the residuals there (1.4826 x median absolute residual, within
[0.002, 0.05]), then a parabola through the best fine point and its neighbours.

Only changes of velocity make the offset observable (a uniform motion moves every frame by the same
amount), so pairs of frames up to ``max_dt`` apart are used in both directions, and a trial needs some
changes of motion (turns, bumps) over its length. On synthetic yards (tools/bench_clock_offset.py) 48
frames (9.6 s) gave errors within 5 ms in 7 of 8 trials; the eighth drives a steady arc, which leaves the
offset unobservable even with exact poses, and its standard error (22 ms) says so. 12 frames (2.4 s)
gave errors within 5 ms in about half the trials. The mocap is smoothed first (cubic smoothing
splines on overlapping chunks, penalties by cross-validation, :func:`smooth_mocap`): its sample noise
otherwise ripples C at the mocap period and biases the peak by several milliseconds.

Confidence: a delete-a-group jackknife over up to 20 contiguous blocks of frames gives the standard error
of the offset (it cannot see errors common to all frames, such as the mocap noise left after smoothing);
the report also gives C at the estimate, at the stored offset and at zero, and says when the peak lies on
the edge of the search window (the true offset may then lie outside it).
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from scipy.linalg import solveh_banded

from ctem.errors import CtemError
from ctem.geometry.rotation import continuous
from ctem.geometry.se3 import invert
from ctem.geometry.trajectory import PoseTrajectory
from ctem.io.atomic import atomic_file
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import write_json

REPORT_SCHEMA = "clock_offset"
REPORT_NAME = "clock_offset.json"
PLOT_NAME = "clock_offset.png"
MIN_TAU, MAX_TAU, START_TAU = 0.002, 0.05, 0.01
JACKKNIFE_GROUPS = 20
MIN_SUPPORT = 500
WEAK = 0.01  # s: a 95 % half-width beyond this gets a warning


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


# --- mocap smoothing -------------------------------------------------------------------------------

def spline_fit(t: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    """Cubic smoothing spline through (t (n,), Y (n, c)) at its knots: argmin sum (y - g)^2 + lam int g''^2.

    Reinsch's form: (R + lam Q^T Q) gamma = Q^T y, g = y - lam Q gamma, a banded solve (the same values as
    ``scipy.interpolate.make_smoothing_spline`` with that ``lam``).
    """
    t = np.asarray(t, np.float64)
    Y = np.asarray(Y, np.float64)
    h = np.diff(t)
    a, c = 1.0 / h[:-1], 1.0 / h[1:]
    b = -a - c
    ab = np.zeros((3, len(t) - 2))  # upper banded storage of the symmetric pentadiagonal matrix
    ab[2] = (h[:-1] + h[1:]) / 3.0 + lam * (a * a + b * b + c * c)
    ab[1, 1:] = h[1:-1] / 6.0 + lam * (b[:-1] * a[1:] + c[:-1] * b[1:])
    ab[0, 2:] = lam * c[:-2] * a[2:]
    gamma = solveh_banded(ab, a[:, None] * Y[:-2] + b[:, None] * Y[1:-1] + c[:, None] * Y[2:])
    QG = np.zeros_like(Y)
    QG[:-2] += a[:, None] * gamma
    QG[1:-1] += b[:, None] * gamma
    QG[2:] += c[:, None] * gamma
    return Y - lam * QG


LOG_LAMS = np.arange(-16.0, 4.01, 0.25)


def gcv_smooth(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Smoothing splines of every column of Y (n, c) with the penalty chosen per column by generalised
    cross-validation, GCV = mean squared residual / (1 - tr(H) / n)^2, over ``LOG_LAMS`` (quarter decades);
    tr(H) / n is estimated from the fit's response to unit impulses at three interior samples."""
    n, k = Y.shape
    if n < 8:
        return Y.copy()
    probes = np.linspace(n // 4, 3 * n // 4, 3).astype(int)
    E = np.zeros((n, 3))
    E[probes, np.arange(3)] = 1.0
    rhs = np.concatenate([Y, E], 1)
    best = np.full(k, np.inf)
    out = Y.copy()
    for ll in LOG_LAMS:
        F = spline_fit(t, rhs, 10.0**ll)
        h = float(np.mean(F[probes, k + np.arange(3)]))
        if h >= 1.0:
            continue
        score = np.mean((Y - F[:, :k]) ** 2, axis=0) / (1.0 - h) ** 2
        better = score < best
        best[better] = score[better]
        out[:, better] = F[:, :k][:, better]
    return out


def smooth_mocap(stamps: np.ndarray, poses: np.ndarray, max_gap: float = 0.1, chunk: float = 1.6,
                 step: float = 0.4, needed: list[tuple[float, float]] | None = None) -> np.ndarray:
    """(M,) stamps, (M, 7) poses -> (M, 7) poses with the sample noise smoothed away, sharp motion kept.

    Each channel (tx ty tz qx qy qz qw, quaternions sign-continuous) is fitted by cubic smoothing splines
    (:func:`gcv_smooth`) on overlapping chunks of ``chunk`` seconds every ``step`` seconds, blended with
    weights peaking at the chunk centres: the penalty follows the local motion, so a wheel rolling over a
    stone is not smeared (one penalty for a whole trial would, and bias the offset there) while calm
    stretches lose their noise. Segments between gaps longer than ``max_gap`` are fitted separately.
    ``needed``: smooth only around these time intervals (others keep their samples). Quaternions are
    renormalised.
    """
    stamps = np.asarray(stamps, np.float64)
    raw = np.asarray(poses, np.float64).copy()
    raw[:, 3:7] = continuous(raw[:, 3:7])
    acc = np.zeros_like(raw)
    wsum = np.zeros(len(stamps))
    breaks = np.flatnonzero(np.diff(stamps) > max_gap) + 1
    for seg in np.split(np.arange(len(stamps)), breaks):
        t = stamps[seg]
        if len(seg) < 8:
            continue
        centres = t[0] + np.arange(int(np.ceil((t[-1] - t[0]) / step)) + 1) * step
        for cc in centres:
            if needed is not None and not any(a - chunk <= cc <= b + chunk for a, b in needed):
                continue
            sel = np.flatnonzero((t >= cc - chunk / 2) & (t <= cc + chunk / 2))
            if len(sel) < 8:
                continue
            fit = gcv_smooth(t[sel], raw[seg[sel]])
            w = 1e-3 + np.cos(np.pi * (t[sel] - cc) / chunk) ** 2
            acc[seg[sel]] += w[:, None] * fit
            wsum[seg[sel]] += w
    out = raw.copy()
    done = wsum > 0
    out[done] = acc[done] / wsum[done, None]
    out[:, 3:7] /= np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
    return out


def _covered(traj: PoseTrajectory, t: np.ndarray, lo: float, hi: float) -> np.ndarray:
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


# --- the consistency score ---------------------------------------------------------------------------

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
                            "cannot estimate the clock offset (raise --max-dt?)")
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


def _peak(x: np.ndarray, y: np.ndarray) -> float:
    """Location of the maximum of y(x) on a uniform grid, refined by a parabola through its neighbours."""
    k = int(np.argmax(y))
    if k == 0 or k == len(y) - 1:
        return float(x[k])
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    den = y0 - 2 * y1 + y2
    shift = 0.0 if den >= 0 else 0.5 * (y0 - y2) / den
    return float(x[k] + np.clip(shift, -0.5, 0.5) * (x[1] - x[0]))


def estimate_clock_offset(
    rec: Recording,
    search: float = 0.2,
    *,
    max_dt: float = 1.0,
    points: int = 3000,
    max_pairs: int = 120,
    max_frames: int = 60,
    smooth: bool = True,
    seed: int = 0,
) -> ClockOffsetEstimate:
    """Estimate the clock offset of ``rec`` (s; mocap = camera + offset) within ``stored +- search``.

    ``max_dt``: largest time between the two frames of a pair (s); ``points``: depth pixels sampled per
    frame; ``max_pairs`` / ``max_frames``: caps (evenly spread) on pairs and frames used; ``smooth``:
    smooth the mocap first (:func:`smooth_mocap`); ``seed``: pixel sampling (same seed, same result).
    """
    for name, value, lo in (("search", search, 1e-4), ("max-dt", max_dt, 1e-6), ("points", points, 10),
                            ("max-pairs", max_pairs, 1), ("max-frames", max_frames, 3)):
        if not np.isfinite(value) or value < lo:
            raise CtemError(f"--{name} must be at least {lo}, got {value}")
    stored = float(rec.info.clock_offset)
    lo, hi = stored - search, stored + search
    reach = [(float(t) + min(lo, 0.0) - 0.5, float(t) + max(hi, 0.0) + 0.5) for t in rec.stamps]
    poses = smooth_mocap(rec.mocap_stamps, rec.mocap_poses, 0.1, needed=reach) if smooth else rec.mocap_poses
    traj = PoseTrajectory(rec.mocap_stamps, poses, max_gap=0.1, name=f"{rec.path}: /mocap")
    usable = np.flatnonzero(_covered(traj, rec.stamps, min(lo, 0.0), max(hi, 0.0)))
    if len(usable) < 3:
        raise CtemError(f"{rec.path}: fewer than three frames have mocap coverage over the whole search window "
                        f"[{lo:.3f}, {hi:.3f}] s; cannot estimate the clock offset (smaller --search?)")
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
                        f"the whole search window; cannot estimate the clock offset (smaller --search or --max-dt?)")
    coarse = np.array([float(np.mean(k[support])) for k in kernels])
    del kernels
    prob.restrict(support)
    best = float(grid[int(np.argmax(coarse))])
    tau = prob.scale(best)
    fine = best + np.linspace(-2 * step, 2 * step, 41)
    fine = fine[(fine >= lo - 1e-12) & (fine <= hi + 1e-12)]
    per_pair = np.array([prob.pair_scores(d, tau) for d in fine])  # (F, P)
    fine_scores = np.array([prob.score(s) for s in per_pair])
    offset = _peak(fine, fine_scores)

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
        estimates.append(_peak(fine, curve))
    jack = np.asarray(estimates)
    m = len(jack)
    stderr = float(np.sqrt((m - 1) / m * np.sum((jack - jack.mean()) ** 2))) if m > 1 else float(search)

    def at(d: float) -> float | None:
        if not np.all(_covered(traj, prob.stamps, d, d)):
            return None  # some frames have no mocap at this offset
        return prob.score(prob.pair_scores(d, tau))

    edge = offset <= lo + step or offset >= hi - step
    return ClockOffsetEstimate(
        offset=offset, stderr=stderr, consistency=float(at(offset)), consistency_at_stored=float(at(stored)),
        consistency_at_zero=at(0.0), stored_offset=stored, search=(lo, hi), at_edge=bool(edge), tau=tau,
        frames=[int(f) for f in usable], n_pairs=len(prob.pairs), n_points=prob.n_points, grid=grid,
        grid_scores=coarse, fine=fine, fine_scores=fine_scores, jackknife=jack,
    )


# --- storing -----------------------------------------------------------------------------------------

def store_clock_offset(path: Path | str, offset: float) -> None:
    """Set ``/camera`` attribute ``clock_offset`` of the recording at ``path``, atomically.

    The file is copied to a temporary sibling, the copy is modified and checked by opening it as a
    recording, and only then renamed onto ``path``: a failure leaves the original untouched.
    """
    path = Path(path)
    if not np.isfinite(offset):
        raise CtemError(f"{path}: refusing to store a non-finite clock offset ({offset})")
    Recording(path).close()  # the original must be a valid recording
    with atomic_file(path, overwrite=True) as tmp:
        with open(path, "rb") as src, open(tmp, "wb") as dst:
            while chunk := src.read(1 << 22):
                dst.write(chunk)
            dst.flush()
            os.fsync(dst.fileno())
        _set_clock_offset(tmp, offset)
        Recording(tmp).close()


def _set_clock_offset(path: Path, offset: float) -> None:
    with h5py.File(path, "r+") as f:
        f["camera"].attrs["clock_offset"] = float(offset)


def plot_estimate(est: ClockOffsetEstimate, path: Path | str, title: str = "") -> None:
    """A picture of the consistency curve (coarse and fine) with the estimate and its 95 % interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ctem.io.atomic import write_bytes

    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
    ax.plot(est.grid * 1e3, est.grid_scores, "o-", ms=3, color="#4c72b0", label="coarse (start tau)")
    ax2 = ax.twinx()
    ax2.plot(est.fine * 1e3, est.fine_scores, "-", color="#dd8452", label=f"fine (tau {est.tau:.3f})")
    lo, hi = est.interval95
    ax.axvspan(lo * 1e3, hi * 1e3, color="#55a868", alpha=0.25, label="95 % interval")
    ax.axvline(est.offset * 1e3, color="#55a868", lw=1.5)
    ax.set_xlabel("clock offset (ms), mocap = camera + offset")
    ax.set_ylabel("consistency (coarse)")
    ax2.set_ylabel("consistency (fine)")
    ax.set_title(title or f"clock offset {est.offset * 1e3:.1f} +- {est.stderr * 1e3:.1f} ms")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="lower center")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def estimate_trial_clock_offset(
    collection: Path | str,
    trial: str,
    search: float = 0.2,
    *,
    store: bool = False,
    **options: Any,
) -> ClockOffsetEstimate:
    """Estimate the clock offset of one trial of a collection; with ``store``, write it into the recording
    (atomically) and write ``trials/<trial>/clock_offset.json`` and ``clock_offset.png`` beside it.

    ``options`` are passed to :func:`estimate_clock_offset`.
    """
    t = Collection.open(collection).trial(trial)
    with Recording(t.recording_path) as rec:
        est = estimate_clock_offset(rec, search, **options)
    if store:
        store_clock_offset(t.recording_path, est.offset)
        write_json(t.dir / REPORT_NAME, est.to_json(trial, str(t.recording_path), True), REPORT_SCHEMA)
        plot_estimate(est, t.dir / PLOT_NAME, f"trial {trial}: clock offset {est.offset * 1e3:.1f} "
                                              f"+- {est.stderr * 1e3:.1f} ms")
    return est


def estimate_clock_offsets(
    collection: Path | str,
    trials: list[str] | None = None,
    search: float = 0.2,
    *,
    store: bool = False,
    **options: Any,
) -> dict[str, ClockOffsetEstimate]:
    """Estimate (and with ``store``, store) the clock offset of the named trials (all trials with a recording
    when None) and print a table; returns {trial: estimate}. ``options`` as :func:`estimate_clock_offset`."""
    from rich.table import Table

    from ctem.console import console, is_quiet, warn

    coll = Collection.open(collection)
    chosen = coll.trials(trials)
    if not trials:
        chosen = [t for t in chosen if t.recording_path.is_file()]
        if not chosen:
            raise CtemError(f"{coll.root}: no trial with a recording")
    results = {}
    for t in chosen:
        results[t.id] = estimate_trial_clock_offset(coll.root, t.id, search, store=store, **options)
    table = Table(title="camera-mocap clock offset (mocap = camera + offset)")
    for col in ("trial", "offset ms", "+- ms", "95 % ms", "consistency", "at stored", "frames", "stored"):
        table.add_column(col, justify="left" if col == "trial" else "right", no_wrap=True)
    for tid, e in results.items():
        lo, hi = e.interval95
        table.add_row(tid, f"{e.offset * 1e3:+.1f}", f"{e.stderr * 1e3:.1f}", f"{lo * 1e3:+.0f}..{hi * 1e3:+.0f}",
                      f"{e.consistency:.4f}", f"{e.consistency_at_stored:.4f}", str(len(e.frames)),
                      "yes" if store else "no")
    if not is_quiet():
        console.print(table)
    for tid, e in results.items():
        if 1.96 * e.stderr > WEAK:
            warn(f"trial {tid}: the motion hardly constrains the offset (standard error {e.stderr * 1e3:.1f} ms); "
                 "a longer trial with turns or bumps pins it better")
        if e.at_edge:
            warn(f"trial {tid}: the peak is at the edge of the search window; the true offset may lie outside "
                 "(raise --search)")
    return results


def describe(est: ClockOffsetEstimate) -> str:
    """One line for people."""
    lo, hi = est.interval95
    text = (f"clock offset {est.offset * 1e3:+.1f} ms +- {est.stderr * 1e3:.1f} ms (95 % {lo * 1e3:+.1f} to "
            f"{hi * 1e3:+.1f} ms); consistency {est.consistency:.4f} (stored offset {est.stored_offset * 1e3:+.1f} ms: "
            f"{est.consistency_at_stored:.4f})")
    if est.at_edge:
        text += "; the peak is at the edge of the search window: the true offset may lie outside (raise --search)"
    return text


__all__ = ["ClockOffsetEstimate", "describe", "estimate_clock_offset", "estimate_clock_offsets",
           "estimate_trial_clock_offset",
           "plot_estimate", "smooth_mocap", "store_clock_offset"]
