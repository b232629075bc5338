"""One trial's evidence for the calibration: sampled depth points (and bright-edged pixels for the photometric
term) of frame pairs, moved between the frames under a candidate (T_body_camera, clock offset) and compared with
the other frame's depth and colour.

The candidate is a correction ``x`` of the prior: ``x[:3]`` a rotation vector in degrees about the **body** axes,
``x[3:6]`` a translation in millimetres along the body axes, ``x[6]`` a clock-offset change in milliseconds and
``x[7:9]`` the depth stream's registration error, a rotation in degrees about the colour camera's x and y axes::

    T_body_camera(x) = [Rot(x[:3]) R0 | t0 + x[3:6] / 1000],   offset(x) = offset0 + x[6] / 1000,
    p_colour = Q(x) p_depth,   Q(x) = Rot((x[7], x[8], 0))

so that the translation is the camera's position in the body frame and a direction of ``x`` reads in words.

The registration: an RGB-D sensor registers its depth into the colour frame with its factory extrinsics, which are
reported to leave about a pixel of misregistration; a point back-projected from the registered depth map then lies
where the colour camera would see it turned by ``Q``. Depth compared with depth sees the camera ``X Q``, colour
compared with colour the camera ``X``; without ``Q`` one extrinsic splits the difference, with millimetres of
translation (docs/calibration.md). A depth point of a pair moves with ``Q^-1 T_rel Q`` (depth-map coordinates in
both frames); a photometric point stays on its colour pixel's ray, at the depth the map holds where ``Q^-1`` puts
that ray, and moves with ``T_rel``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ctem.errors import CtemError
from ctem.geometry.se3 import invert
from ctem.geometry.trajectory import PoseTrajectory
from ctem.io.recording import Recording
from ctem.labels.clock.estimate import covered
from ctem.labels.clock.smoothing import smooth_mocap

EDGE_JUMP = 0.05
"""Relative depth range (3x3) from which a depth pixel counts as an occluding edge (mixed pixels): dropped."""
BLUR_PX = 1.0
"""Gaussian blur (sigma, px) of the maps compared against: a smoother cost, gradients that see past the noise."""
MAX_WIDTH = 640
"""Images wider than this are reduced by an integer factor first (the depth noise dominates a finer grid)."""
PENALTY = 0.5 * np.log1p(100.0)
"""Robust cost of a point that leaves the view or lands on a hole: that of a residual of 10 scales."""


def extrinsic(T0: np.ndarray, x: np.ndarray) -> np.ndarray:
    """T_body_camera of correction ``x`` (degrees, mm in body axes) of the prior ``T0``."""
    T = np.array(T0, np.float64)
    T[:3, :3] = Rotation.from_rotvec(np.radians(x[:3])).as_matrix() @ T[:3, :3]
    T[:3, 3] = T[:3, 3] + np.asarray(x[3:6], np.float64) / 1000.0
    return T


def correction(T0: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The (6,) correction that turns ``T0`` into ``T`` (inverse of :func:`extrinsic`)."""
    rv = Rotation.from_matrix(T[:3, :3] @ T0[:3, :3].T).as_rotvec()
    return np.concatenate([np.degrees(rv), (T[:3, 3] - T0[:3, 3]) * 1000.0])


NX = 9
"""Length of one trial's correction ``x``: 6 extrinsic, 1 clock offset, 2 registration."""
REGISTRATION = slice(7, 9)
"""Where the registration rotation sits in ``x``."""


def registration(x: np.ndarray) -> np.ndarray:
    """(3, 3) Q of correction ``x``: colour-frame point = Q @ depth-map point."""
    return Rotation.from_rotvec(np.radians([x[7], x[8], 0.0])).as_matrix()


@dataclass
class Term:
    """Points of one term: (K, 3) float32 in their first frame (the photometric term: their pixels' rays, z = 1,
    the depth read under the registration, see :meth:`TrialProblem._photo_points`), (K,) pair index, (K,) source
    value (photometric)."""

    points: np.ndarray
    pair: np.ndarray
    value: np.ndarray | None = None
    slices: list[tuple[int, int]] | None = None  # per pair, its points' range (points are sorted by pair)
    base: np.ndarray | None = None  # (K,) int64 start of the second frame's map in the flat maps
    source: np.ndarray | None = None  # (K,) int64 start of the first frame's map (where a photometric point's
    # depth is read)


def _clean_depth(d: np.ndarray) -> np.ndarray:
    """(H, W) depth with holes (0) and occluding-edge pixels (3x3 range above EDGE_JUMP of the depth) zeroed."""
    valid = d > 0
    k = np.ones((3, 3), np.uint8)
    hi = cv2.dilate(d, k)
    lo = cv2.erode(np.where(valid, d, np.float32(np.inf)).astype(np.float32), k)
    edge = valid & (~np.isfinite(lo) | (hi - lo > EDGE_JUMP * d))
    return np.where(valid & ~edge, d, np.float32(0)).astype(np.float32)


def _blur_valid(d: np.ndarray) -> np.ndarray:
    """Normalised Gaussian blur of the valid depth (holes stay holes)."""
    valid = (d > 0).astype(np.float32)
    num = cv2.GaussianBlur(d * valid, (0, 0), BLUR_PX)
    den = cv2.GaussianBlur(valid, (0, 0), BLUR_PX)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(valid > 0, num / np.maximum(den, 1e-6), 0.0)
    return out.astype(np.float32)


def _reduce(a: np.ndarray, f: int, depth: bool) -> np.ndarray:
    """Reduce an image by the integer factor ``f`` (block means; pixel centres kept). A depth block is valid
    only where all its samples are and they lie within EDGE_JUMP of each other (no mixing across edges)."""
    if f == 1:
        return a
    H, W = a.shape[0] // f * f, a.shape[1] // f * f
    b = a[:H, :W].reshape(H // f, f, W // f, f).astype(np.float32)
    mean = b.mean(axis=(1, 3))
    if not depth:
        return mean
    ok = (b.min(axis=(1, 3)) > 0) & (b.max(axis=(1, 3)) - b.min(axis=(1, 3)) <= EDGE_JUMP * mean)
    return np.where(ok, mean, np.float32(0)).astype(np.float32)


class TrialProblem:
    """Frames, pairs and sampled points of one recording, scored for any correction ``x`` (NX,)."""

    def __init__(self, rec: Recording, *, search_s: float, max_dt: float, points: int, max_pairs: int,
                 max_frames: int, photometric: bool, smooth: bool, seed: int, trial: str = "") -> None:
        self.trial = trial or rec.trial
        self.where = f"{rec.path}"
        self.T0 = np.array(rec.info.T_body_camera, np.float64)
        self.offset0 = float(rec.info.clock_offset)
        lo, hi = self.offset0 - search_s, self.offset0 + search_s
        reach = [(float(t) + lo - 0.5, float(t) + hi + 0.5) for t in rec.stamps]
        poses = smooth_mocap(rec.mocap_stamps, rec.mocap_poses, 0.1, needed=reach) if smooth else rec.mocap_poses
        self.traj = PoseTrajectory(rec.mocap_stamps, poses, max_gap=rec.max_gap, name=f"{rec.path}: /mocap")
        usable = np.flatnonzero(covered(self.traj, rec.stamps, lo, hi))
        if len(usable) < 3:
            raise CtemError(f"{rec.path}: only {len(usable)} frame(s) have mocap over the whole search window "
                            f"[{lo:+.3f}, {hi:+.3f}] s of the clock offset; calibration needs at least 3 frames "
                            "(a longer trial, or a smaller --search-s)")
        if len(usable) > max_frames:
            usable = usable[np.unique(np.linspace(0, len(usable) - 1, max_frames).round().astype(int))]
        self.frames = usable
        self.stamps = rec.stamps[usable]
        H0, W0 = rec.shape
        f = max(1, int(np.ceil(W0 / MAX_WIDTH)))
        self.factor = f
        K = np.array(rec.camera.K, np.float64)
        if f > 1:
            K[0, 0] /= f
            K[1, 1] /= f
            K[0, 2] = (K[0, 2] + 0.5) / f - 0.5
            K[1, 2] = (K[1, 2] + 0.5) / f - 0.5
        self.K = K
        rng = np.random.default_rng(seed)
        n = len(usable)
        depth_pts, photo_pts, photo_val = [], [], []
        maps_d, maps_g = [], []
        empty = 0
        for fr in usable:
            d = _clean_depth(_reduce(rec.depth(int(fr)), f, True))
            g = cv2.cvtColor(rec.color(int(fr)), cv2.COLOR_RGB2GRAY).astype(np.float32)
            g = cv2.GaussianBlur(_reduce(g, f, False), (0, 0), BLUR_PX)
            maps_d.append(_blur_valid(d))
            maps_g.append(g)
            v, u = np.nonzero(d > 0)
            if len(u) < 10:
                empty += 1
                depth_pts.append(np.zeros((0, 3), np.float32))
                photo_pts.append(np.zeros((0, 3), np.float32))
                photo_val.append(np.zeros(0, np.float32))
                continue
            sel = rng.choice(len(u), min(points, len(u)), replace=False)
            depth_pts.append(self._backproject(u[sel], v[sel], d[v[sel], u[sel]]))
            if photometric:
                gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
                gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
                mag = np.hypot(gx, gy)[v, u]
                strong = np.flatnonzero(mag >= np.quantile(mag, 0.6))
                ps = rng.choice(strong, min(points, len(strong)), replace=False)
                photo_pts.append(self._backproject(u[ps], v[ps], np.ones(len(ps), np.float32)))
                photo_val.append(g[v[ps], u[ps]].astype(np.float32))
            else:
                photo_pts.append(np.zeros((0, 3), np.float32))
                photo_val.append(np.zeros(0, np.float32))
        if empty == n:
            raise CtemError(f"{rec.path}: /camera/depth: no frame of the trial has valid depth (frames "
                            f"{int(usable[0])}..{int(usable[-1])} are all holes); calibration needs depth")
        self.depth = np.stack(maps_d)
        self.gray = np.stack(maps_g)
        pairs = [(i, j) for i in range(n) for j in range(n)
                 if i != j and abs(self.stamps[j] - self.stamps[i]) <= max_dt and len(depth_pts[i])]
        if len(pairs) > max_pairs:
            keep = np.unique(np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int))
            pairs = [pairs[k] for k in keep]
        if not pairs:
            raise CtemError(f"{rec.path}: no two frames with valid depth lie within {max_dt} s of each other; "
                            "calibration compares nearby frames (a larger --max-dt?)")
        self.pairs = np.asarray(pairs, int)
        self.depth_term = self._term(depth_pts, None)
        self.photo_term = self._term(photo_pts, photo_val) if photometric else None

    def _backproject(self, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        K = self.K
        x = (u - K[0, 2]) / K[0, 0] * z
        y = (v - K[1, 2]) / K[1, 1] * z
        return np.stack([x, y, z], -1).astype(np.float32)

    def _term(self, pts: list[np.ndarray], vals: list[np.ndarray] | None) -> Term:
        counts = np.array([len(pts[i]) for i, _ in self.pairs])
        P = np.concatenate([pts[i] for i, _ in self.pairs]).astype(np.float32)
        V = np.concatenate([vals[i] for i, _ in self.pairs]).astype(np.float32) if vals is not None else None
        ends = np.cumsum(counts)
        pair = np.repeat(np.arange(len(self.pairs)), counts)
        H, W = self.depth.shape[1:]
        base = self.pairs[pair, 1].astype(np.int64) * (H * W)
        source = self.pairs[pair, 0].astype(np.int64) * (H * W)
        return Term(P, pair, V, list(zip((ends - counts).tolist(), ends.tolist(), strict=True)), base, source)

    # --- evaluation ---------------------------------------------------------------------------------
    def relative(self, x: np.ndarray) -> np.ndarray:
        """(P, 4, 4) float32 transforms from each pair's first camera frame into its second under ``x``."""
        X = extrinsic(self.T0, x)
        T_wc = self.traj.interpolate(self.stamps + self.offset0 + x[6] / 1000.0) @ X
        return (invert(T_wc[self.pairs[:, 1]]) @ T_wc[self.pairs[:, 0]]).astype(np.float32)

    def transforms(self, x: np.ndarray, T: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(the pairs' relative transforms (P, 4, 4), the depth term's (P, 4, 4), Q (4, 4)) float32 under ``x``:
        a photometric point (colour frame, see :meth:`_photo_points`) moves with ``T_rel``, a depth point
        (depth-map coordinates) with ``Q^-1 T_rel Q`` (``T``: :meth:`relative` at ``x`` when already computed)."""
        T = self.relative(x) if T is None else T
        Q = np.eye(4)
        Q[:3, :3] = registration(x)
        return T, (invert(Q) @ T.astype(np.float64) @ Q).astype(np.float32), Q.astype(np.float32)

    def _move(self, term: Term, T: np.ndarray, points: np.ndarray | None = None,
              translate: bool = True) -> np.ndarray:
        """(K, 3) the term's points (or ``points``, in the same order) moved with their pairs' transforms T
        (P, 4, 4) (rotation + translation, or only the linear part of a derivative when it is what T holds;
        ``translate=False``: the rotation alone)."""
        pts = term.points if points is None else points
        p = np.empty_like(pts)
        for k, (a, b) in enumerate(term.slices):
            np.matmul(pts[a:b], T[k, :3, :3].T, out=p[a:b])
            if translate:
                p[a:b] += T[k, :3, 3]
        return p

    def _lookup(self, maps: np.ndarray, term: Term, p: np.ndarray, need_valid: bool, grad: bool = False,
                base: np.ndarray | None = None):
        """Sample the second frames' maps (``base``: other frames' starts) where the moved points ``p`` project:
        (value, ok) and with ``grad`` also the bilinear gradients along u and v."""
        px, py, z = p[:, 0], p[:, 1], p[:, 2]
        n, H, W = maps.shape
        K = self.K
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / z
            u = px * inv * np.float32(K[0, 0]) + np.float32(K[0, 2])
            v = py * inv * np.float32(K[1, 1]) + np.float32(K[1, 2])
            ok = (z > 1e-3) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
        u = np.where(ok, u, np.float32(0))
        v = np.where(ok, v, np.float32(0))
        u0 = np.minimum(u.astype(np.int64), W - 2)
        v0 = np.minimum(v.astype(np.int64), H - 2)
        a, b = u - u0, v - v0
        idx = (term.base if base is None else base) + v0 * W + u0
        D = maps.reshape(-1)
        d00, d01, d10, d11 = D[idx], D[idx + 1], D[idx + W], D[idx + W + 1]
        if need_valid:
            ok &= (d00 > 0) & (d01 > 0) & (d10 > 0) & (d11 > 0)
        top = d00 + a * (d01 - d00)
        val = top + b * (d10 + a * (d11 - d10) - top)
        if not grad:
            return val, ok
        gu = (1 - b) * (d01 - d00) + b * (d11 - d10)
        gv = (1 - a) * (d10 - d00) + a * (d11 - d01)
        return val, ok, gu, gv

    def _photo_points(self, Q: np.ndarray, dQ: dict | None = None):
        """The photometric points in their own colour frame under the registration ``Q`` (4, 4): each stays on
        its pixel's ray, at the depth that the registered depth map holds where ``Q^-1`` puts that ray (the grey
        value stays the sampled one: no interpolation of the colour that a shift could smooth). Returns (points
        (K, 3), ok (K,), {column: d points}) for the derivatives ``dQ`` ({column: dQ (4, 4)})."""
        term = self.photo_term
        rays = term.points
        Qi = Q[:3, :3].T
        r = rays @ Qi.T
        z, ok, gu, gv = self._lookup(self.depth, term, r, True, grad=True, base=term.source)
        inv = np.float32(1) / np.where(ok, r[:, 2], np.float32(1))
        P = rays * (z * inv)[:, None]
        dP = {}
        for c, dq in (dQ or {}).items():
            dQi = dq[:3, :3].T  # d(Q^-1) = d(Q^T) for a rotation
            dr = rays @ dQi.T
            du, dv = self._projection_derivative(r, dr, inv)
            dz = gu * du + gv * dv
            dP[c] = rays * (dz * inv - z * dr[:, 2] * inv * inv)[:, None]
        return P, ok, dP

    def residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Relative depth residuals (K_d,), their validity, photometric residuals (K_p,) in grey levels and
        their validity (None without the photometric term), under correction ``x``."""
        T, Td, Q = self.transforms(x)
        p = self._move(self.depth_term, Td)
        z = p[:, 2]
        zj, ok = self._lookup(self.depth, self.depth_term, p, True)
        with np.errstate(divide="ignore", invalid="ignore"):
            rd = np.where(ok, (z - zj) / np.where(ok, z, np.float32(1)), np.float32(0))
        if self.photo_term is None:
            return rd, ok, None, None
        P, oks, _ = self._photo_points(Q)
        gj, okp = self._lookup(self.gray, self.photo_term, self._move(self.photo_term, T, P), False)
        okp &= oks
        rp = np.where(okp, gj - self.photo_term.value, np.float32(0))
        return rd, ok, rp, okp

    def _projection_derivative(self, p: np.ndarray, dp: np.ndarray, inv: np.ndarray) -> tuple[np.ndarray, ...]:
        """(du, dv) of the projection of points ``p`` (K, 3) moving by ``dp`` (``inv``: 1 / depth)."""
        fx, fy = np.float32(self.K[0, 0]), np.float32(self.K[1, 1])
        du = fx * (dp[:, 0] - p[:, 0] * inv * dp[:, 2]) * inv
        dv = fy * (dp[:, 1] - p[:, 1] * inv * dp[:, 2]) * inv
        return du, dv

    def jacobian(self, x: np.ndarray, cols: np.ndarray, steps: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Per term (depth, then photometric): residuals (K,), ok (K,) and the Jacobian (K, NX) (zero columns
        outside ``cols``) at ``x``: the chain rule through the projection and the bilinear lookups, the
        transforms' derivatives by central differences of ``steps``."""
        T_rel, Td, Q = self.transforms(x)
        dTd, dTp, dQ = {}, {}, {}
        for c in cols:
            e = np.zeros(NX)
            e[c] = steps[c]
            reg = REGISTRATION.start <= c < REGISTRATION.stop  # the colour camera's motion does not change
            plus = self.transforms(x + e, T_rel if reg else None)
            minus = self.transforms(x - e, T_rel if reg else None)
            h = np.float32(2 * steps[c])
            dTd[c] = (plus[1] - minus[1]) / h
            if reg:
                dQ[c] = (plus[2] - minus[2]) / h
            else:
                dTp[c] = (plus[0] - minus[0]) / h
        out = []
        for kind, term, T, dT in (("depth", self.depth_term, Td, dTd), ("photo", self.photo_term, T_rel, dTp)):
            if term is None:
                continue
            P, oks, dP = (None, True, {}) if kind == "depth" else self._photo_points(Q, dQ)
            p = self._move(term, T, P)
            maps = self.depth if kind == "depth" else self.gray
            val, ok, gu, gv = self._lookup(maps, term, p, kind == "depth", grad=True)
            ok &= oks
            z = np.where(ok, p[:, 2], np.float32(1))
            inv = np.float32(1) / z
            J = np.zeros((len(p), NX), np.float32)
            for c in cols:
                if c in dP:  # the photometric point moves in its own frame: carried by the pair's rotation
                    dp = self._move(term, T, dP[c], translate=False)
                else:  # the derivative's translation is dT[:3, 3]: _move adds it
                    dp = self._move(term, dT[c], P)
                du, dv = self._projection_derivative(p, dp, inv)
                if kind == "depth":
                    J[:, c] = val * dp[:, 2] * inv * inv - (gu * du + gv * dv) * inv
                else:
                    J[:, c] = gu * du + gv * dv
            if kind == "depth":
                r = np.where(ok, (p[:, 2] - val) * inv, np.float32(0))
            else:
                r = np.where(ok, val - term.value, np.float32(0))
            J[~ok] = 0
            out.append((r, ok, J))
        return out

    def motion(self) -> tuple[float, float]:
        """Largest rotation (deg) and translation (m) of the body between the frames of a pair (prior offset)."""
        B = self.traj.interpolate(self.stamps + self.offset0)
        rel = invert(B[self.pairs[:, 1]]) @ B[self.pairs[:, 0]]
        ang = np.degrees(np.linalg.norm(Rotation.from_matrix(rel[:, :3, :3]).as_rotvec(), axis=1))
        return float(ang.max()), float(np.linalg.norm(rel[:, :3, 3], axis=1).max())

    def body_rotation_axes(self) -> np.ndarray:
        """(P, 3) rotation vectors (deg) of the body between the frames of each pair, in the body frame."""
        B = self.traj.interpolate(self.stamps + self.offset0)
        rel = invert(B[self.pairs[:, 1]]) @ B[self.pairs[:, 0]]
        return np.degrees(Rotation.from_matrix(rel[:, :3, :3]).as_rotvec())


__all__ = ["BLUR_PX", "EDGE_JUMP", "MAX_WIDTH", "NX", "PENALTY", "REGISTRATION", "Term", "TrialProblem", "correction",
           "extrinsic", "registration"]
