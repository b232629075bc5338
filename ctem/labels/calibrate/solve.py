"""The solve: a robust (Cauchy) Levenberg-Marquardt over one extrinsic correction shared by the trials, one clock
offset per trial and one depth registration shared by the trials (one rig), its standard errors (a linearised
delete-a-block jackknife) and its observability (the eigen-decomposition of the data's Hessian in goal units)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ctem.errors import CtemError
from ctem.labels.calibrate.params import CalibrateParams
from ctem.labels.calibrate.problem import NX, PENALTY, TrialProblem

GOAL = np.array([0.05, 0.05, 0.05, 1.0, 1.0, 1.0, 2.0, 0.05, 0.05])
"""The goal per parameter (deg, deg, deg, mm, mm, mm, ms, deg, deg): directions are weighed in these units."""
STEP = np.array([0.05, 0.05, 0.05, 0.5, 0.5, 0.5, 0.5, 0.05, 0.05])
"""Central-difference steps of the Jacobian (deg, mm, ms)."""
NAMES = ("rotation about body x", "rotation about body y", "rotation about body z", "translation along body x",
         "translation along body y", "translation along body z", "clock offset",
         "depth registration about camera x", "depth registration about camera y")
UNITS = ("deg", "deg", "deg", "mm", "mm", "mm", "ms", "deg", "deg")
REGISTRATION_SIGMA = 1.0
"""deg: the prior's pull on the depth registration (a misregistration of several pixels would show at a glance)."""
SCALE_D = (0.002, 0.05)
"""Bounds of the depth term's robust scale (relative depth)."""
SCALE_P = (2.0, 40.0)
"""Bounds of the photometric term's robust scale (grey levels)."""
MIN_MOTION = (0.5, 0.005)
"""deg, m: a trial whose body moves less than this between any two paired frames shows nothing."""


@dataclass
class Linear:
    """One trial's robust linearisation at x: H (NX, NX), g (NX,), and per jackknife block the parts of both
    that pairs touching the block contribute."""

    H: np.ndarray
    g: np.ndarray
    cost: float
    Hb: list[np.ndarray] = field(default_factory=list)
    gb: list[np.ndarray] = field(default_factory=list)


def _rho(s: np.ndarray) -> np.ndarray:
    return 0.5 * np.log1p(s * s)


class Scales:
    """The robust scales of the two terms and the photometric weight."""

    def __init__(self, depth: float, photo: float, weight: float) -> None:
        self.depth, self.photo, self.weight = depth, photo, weight

    @classmethod
    def at(cls, prob: TrialProblem, x: np.ndarray, weight: float) -> Scales:
        rd, ok, rp, okp = prob.residuals(x)
        d = float(np.clip(1.4826 * np.median(np.abs(rd[ok])), *SCALE_D)) if ok.sum() > 50 else SCALE_D[1]
        p = SCALE_P[1]
        if rp is not None and okp.sum() > 50:
            p = float(np.clip(1.4826 * np.median(np.abs(rp[okp])), *SCALE_P))
        return cls(d, p, weight if rp is not None else 0.0)


def cost(prob: TrialProblem, x: np.ndarray, sc: Scales, support: tuple[np.ndarray, np.ndarray | None]) -> float:
    """The robust cost over a fixed support (points valid wherever it is compared; a point of the support that
    leaves the view or lands on a hole here costs PENALTY)."""
    rd, ok, rp, okp = prob.residuals(x)
    sd, sp = support
    c = float(np.sum(np.where(ok[sd], _rho(rd[sd] / sc.depth), PENALTY)))
    if rp is not None and sp is not None and sc.weight > 0:
        c += sc.weight * float(np.sum(np.where(okp[sp], _rho(rp[sp] / sc.photo), PENALTY)))
    return c


def step_costs(prob: TrialProblem, base: tuple, x_new: np.ndarray, sc: Scales) -> tuple[float, float]:
    """Robust costs before and after a step over the points valid at both (``base``: residuals before): a step
    is judged on the same points, so that it neither wins nor loses by points crossing the edge of a hole."""
    new = prob.residuals(x_new)
    c_old = c_new = 0.0
    for k, weight, scale in ((0, 1.0, sc.depth), (2, sc.weight, sc.photo)):
        if base[k] is None or weight <= 0:
            continue
        m = base[k + 1] & new[k + 1]
        c_old += weight * float(np.sum(_rho(base[k][m] / scale)))
        c_new += weight * float(np.sum(_rho(new[k][m] / scale)))
    return c_old, c_new


def consistency(prob: TrialProblem, x: np.ndarray, tau: float = 0.01) -> float:
    """Mean Geman-McClure depth agreement tau^2 / (r^2 + tau^2) of the sampled points (0 where out of view),
    the measure of ``estimate-clock-offset`` with a fixed tau: comparable before and after."""
    rd, ok, _, _ = prob.residuals(x)
    return float(np.mean(np.where(ok, tau * tau / (rd * rd + tau * tau), 0.0)))


def linearise(prob: TrialProblem, x: np.ndarray, sc: Scales, free: np.ndarray, blocks: int) -> Linear:
    """Gauss-Newton normal equations of the IRLS-weighted cost at ``x`` (central differences for the free
    columns), with each jackknife block's share."""
    cols = np.flatnonzero(free)
    lin = prob.jacobian(x, cols, STEP)
    weights = [(sc.depth, 1.0, prob.depth_term.pair)]
    if prob.photo_term is not None:
        weights.append((sc.photo, sc.weight, prob.photo_term.pair))
    terms = [(r, ok, scale, weight, pair) for (r, ok, _), (scale, weight, pair) in zip(lin, weights, strict=True)
             if weight > 0]
    J = [j for (_, _, j), (_, weight, _) in zip(lin, weights, strict=True) if weight > 0]
    okJ = [t[1] for t in terms]
    n = len(prob.frames)
    block_of_frame = np.minimum((np.arange(n) * blocks) // n, blocks - 1)
    H = np.zeros((NX, NX))
    g = np.zeros(NX)
    Hb = [np.zeros((NX, NX)) for _ in range(blocks)]
    gb = [np.zeros(NX) for _ in range(blocks)]
    total = 0.0
    for (r, ok, scale, weight, pair), Jk, okk in zip(terms, J, okJ, strict=True):
        s = r / scale
        total += weight * float(np.sum(np.where(ok, _rho(s), PENALTY)))
        w = np.where(okk, weight / (1.0 + s * s), 0.0)
        Js = Jk.astype(np.float64) / scale
        Jw = Js * w[:, None]
        H += Jw.T @ Js
        g += Jw.T @ s
        bi = block_of_frame[prob.pairs[pair, 0]]
        bj = block_of_frame[prob.pairs[pair, 1]]
        for b in range(blocks):
            m = (bi == b) | (bj == b)
            Hb[b] += Jw[m].T @ Js[m]
            gb[b] += Jw[m].T @ s[m]
    return Linear(H, g, total, Hb, gb)


@dataclass
class Solution:
    """The pooled estimate: ``x`` (8 + T,) in deg / mm / ms (see :func:`trial_index`), the mask of estimated
    parameters, the data Hessian (8 + T, 8 + T) in those units, the jackknife replicas (B, 8 + T), the robust scales
    per trial, the Levenberg-Marquardt iterations, whether it converged, and where it started."""

    x: np.ndarray
    free: np.ndarray
    H: np.ndarray
    replicas: np.ndarray
    scales: list[Scales]
    iterations: int
    converged: bool
    start: np.ndarray  # (8 + T,) where the solve started


def trial_index(k: int, T: int) -> np.ndarray:
    """(NX,) where trial k's correction lies in the pooled vector of T trials: the 6 shared extrinsic parameters,
    then one clock offset per trial, then the 2 shared registration parameters."""
    return np.r_[0:6, 6 + k, 6 + T, 7 + T]


def _unpack(x: np.ndarray, k: int, T: int) -> np.ndarray:
    """Trial k's (NX,) correction from the pooled vector."""
    return x[trial_index(k, T)]


def _assemble(lins: list[Linear], T: int) -> tuple[np.ndarray, np.ndarray, float]:
    N = 8 + T
    H = np.zeros((N, N))
    g = np.zeros(N)
    c = 0.0
    for k, lin in enumerate(lins):
        idx = trial_index(k, T)
        H[np.ix_(idx, idx)] += lin.H
        g[idx] += lin.g
        c += lin.cost
    return H, g, c


def coarse_offsets(probs: list[TrialProblem], search_s: float) -> np.ndarray:
    """Per trial, the clock-offset change (ms) with the least robust depth cost over a 41-step grid at the prior
    extrinsic (the Gauss-Newton start)."""
    out = []
    grid = np.linspace(-search_s, search_s, 41) * 1000.0
    for p in probs:
        sc = Scales.at(p, np.zeros(NX), 0.0)
        res = [p.residuals(np.r_[np.zeros(6), d, 0.0, 0.0])[:2] for d in grid]
        support = np.logical_and.reduce([ok for _, ok in res])  # points in view at every offset (a fixed support)
        if support.sum() < 100:
            support = np.ones_like(support)
        costs = [float(np.sum(np.where(ok[support], _rho(r[support] / sc.depth), PENALTY))) for r, ok in res]
        out.append(float(grid[int(np.argmin(costs))]))
    return np.asarray(out)


def check_motion(probs: list[TrialProblem]) -> None:
    """Refuse a trial whose body hardly moves between paired frames (nothing could be observable)."""
    for p in probs:
        deg, m = p.motion()
        if deg < MIN_MOTION[0] and m < MIN_MOTION[1]:
            raise CtemError(f"{p.where}: the body moves at most {deg:.2f} deg and {m * 1000:.1f} mm between paired "
                            "frames: too little motion for the extrinsic or the clock offset to be observable; "
                            "record the rig turning about the vertical and tilting over bumps (roll and pitch), "
                            "with changes of speed")


def solve(probs: list[TrialProblem], params: CalibrateParams, basis: np.ndarray | None = None,
          start: np.ndarray | None = None) -> Solution:
    """The pooled robust Levenberg-Marquardt solve over ``x = start + basis @ y`` (default: every estimated
    parameter; the start: the prior with each trial's coarse offset), in two rounds (robust scales at the start,
    then at the first round's estimate); then the data Hessian and the jackknife replicas at the estimate."""
    T = len(probs)
    N = 8 + T
    free = np.zeros(N, bool)
    free[:6] = params.extrinsic
    free[6 : 6 + T] = params.clock
    free[6 + T :] = params.registration and params.photometric > 0  # depth alone cannot tell it from the mount
    if basis is None:
        basis = np.eye(N)[:, free]
    if start is None:
        start = np.zeros(N)
        if params.clock:
            start[6 : 6 + T] = coarse_offsets(probs, params.search_s)
    x = start.copy()
    goal = np.r_[GOAL[:6], [GOAL[6]] * T, GOAL[7:]]
    sigma = np.r_[[params.search_deg] * 3, [params.search_mm] * 3, [params.search_s * 1000.0] * T,
                  [REGISTRATION_SIGMA] * 2]
    P = np.diag(1.0 / sigma**2)  # a pull to the prior: what the data leave unobservable stays there
    B = basis
    PB = B.T @ P @ B
    blocks = params.jackknife
    it_total = 0
    converged = False
    scales: list[Scales] = []

    def lin_all(x: np.ndarray) -> list[Linear]:
        return [linearise(p, _unpack(x, k, T), scales[k], free[trial_index(k, T)], blocks)
                for k, p in enumerate(probs)]

    for _round in range(2):
        scales = [Scales.at(p, _unpack(x, k, T), params.photometric) for k, p in enumerate(probs)]
        mu = 1e-3
        lins = lin_all(x)
        converged = False
        for _ in range(params.iterations):
            it_total += 1
            H, g, _ = _assemble(lins, T)
            Hy = B.T @ H @ B + PB
            gy = B.T @ (g + P @ x)
            accepted = False
            bases = [p.residuals(_unpack(x, k, T)) for k, p in enumerate(probs)]
            for _try in range(8):
                delta = B @ -np.linalg.solve(Hy + mu * np.diag(np.diag(Hy)), gy)
                xn = x + delta
                both = [step_costs(p, bases[k], _unpack(xn, k, T), scales[k]) for k, p in enumerate(probs)]
                c_old = sum(b[0] for b in both) + 0.5 * x @ P @ x
                c_new = sum(b[1] for b in both) + 0.5 * xn @ P @ xn
                if c_new <= c_old:
                    accepted = True
                    mu = max(mu / 3.0, 1e-12)
                    break
                mu *= 4.0
            if not accepted:
                converged = True
                break
            x = xn
            lins = lin_all(x)
            if np.all(np.abs(delta) / goal < 0.02):
                converged = True
                break
    H, g, _ = _assemble(lins, T)
    # linearised delete-a-block jackknife: x_-b = x - B (B'(H - H_b + P)B)^-1 B'(g - g_b + P x)
    reps = []
    for k, lin in enumerate(lins):
        idx = trial_index(k, T)
        for b in range(blocks):
            Hd = np.zeros((N, N))
            gd = np.zeros(N)
            Hd[np.ix_(idx, idx)] = lin.Hb[b]
            gd[idx] = lin.gb[b]
            A = B.T @ (H - Hd + P) @ B
            reps.append(x - B @ np.linalg.solve(A, B.T @ (g - gd + P @ x)))
    return Solution(x, free, H, np.asarray(reps), scales, it_total, converged, start)


def self_support(prob: TrialProblem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The points valid at ``x`` (each term): the support over which a step is judged."""
    _, ok, _, okp = prob.residuals(x)
    return ok, okp


__all__ = ["GOAL", "MIN_MOTION", "NAMES", "REGISTRATION_SIGMA", "STEP", "UNITS", "Linear", "Scales", "Solution",
           "coarse_offsets", "check_motion", "consistency", "cost", "linearise", "self_support", "solve", "step_costs",
           "trial_index"]
