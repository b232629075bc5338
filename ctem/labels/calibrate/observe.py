"""Observability: the eigen-decomposition of the data's Hessian in goal units (1 mm, 0.05 degree, 2 ms) with its
scale taken from the jackknife; directions whose standard error exceeds ``weak`` goals are unobservable, said in
words (with what motion would make them observable), and keep the prior."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.errors import CtemError
from ctem.geometry.se3 import invert
from ctem.labels.calibrate.problem import TrialProblem
from ctem.labels.calibrate.solve import GOAL, NAMES, UNITS, Solution, check_motion, solve

STRONG = 1e-3
"""Eigen-directions with at least this share of the largest eigenvalue set the jackknife's scale."""
MIXED = 0.1
"""A parameter with more than this squared share in the unobservable subspace is not observable on its own."""


@dataclass
class Observability:
    """What the data pin down: the final correction ``x`` (prior kept in unobservable directions), per
    parameter its standard error (None where not observable) and flag, and the unobservable directions in
    words."""

    x: np.ndarray
    stderr: list[float | None]
    observable: list[bool]
    directions: list[str]
    spectrum: list[float]  # standard error along each eigen-direction, goal units, ascending
    basis: np.ndarray  # (N, r) the observable directions in deg / mm / ms (what a second solve may change)


def parameter_names(trials: list[str]) -> list[str]:
    """Names of the pooled parameters: six of the extrinsic, one clock offset per trial, two of the registration."""
    return list(NAMES[:6]) + [f"clock offset of {t}" for t in trials] + list(NAMES[7:])


def _goal(n_trials: int) -> np.ndarray:
    return np.r_[GOAL[:6], [GOAL[6]] * n_trials, GOAL[7:]]


def _unit(i: int, n_trials: int) -> str:
    """The unit of pooled parameter ``i``."""
    return UNITS[i] if i < 6 else "ms" if i < 6 + n_trials else UNITS[7]


ARC_SPREAD = 0.1
"""A trial drives a steady arc when its body twist (turn rate and velocity between frames) varies by less than
this share of its mean: then a clock offset is exactly a turn of the mount (see :func:`arc_direction`)."""


def steady_arc(prob: TrialProblem) -> np.ndarray | None:
    """The mean body twist (rad/s about, m/s along the body axes; (6,)) of a trial that drives a steady arc, else
    None."""
    B = prob.traj.interpolate(prob.stamps + prob.offset0)
    if len(B) < 3:
        return None
    rel = invert(B[:-1]) @ B[1:]
    dt = np.diff(prob.stamps)[:, None]
    tw = np.concatenate([Rotation.from_matrix(rel[:, :3, :3]).as_rotvec() / dt, rel[:, :3, 3] / dt], 1)
    mean = tw.mean(0)
    spread = np.linalg.norm(tw - mean, axis=1).mean() / max(np.linalg.norm(mean), 1e-9)
    return mean if spread < ARC_SPREAD else None


def arc_direction(twist: np.ndarray, T0: np.ndarray, offset_index: int, n: int) -> np.ndarray:
    """(n,) the parameter change (deg, mm, ms) that a steady arc cannot see: 1 ms more clock offset with the mount
    turned back by what the body turns and moves in 1 ms. On an arc T_world_body(t + d) = T_world_body(t)
    exp(d xi), so T_world_body(t + offset + d) exp(-d xi) T_body_camera is the same camera pose: to first order
    the rotation changes by -d omega and the translation by -d (omega x t0 + v)."""
    w, v = twist[:3], twist[3:]
    d = 1e-3  # s: one ms of offset
    u = np.zeros(n)
    u[:3] = -np.degrees(w) * d
    u[3:6] = -(np.cross(w, T0[:3, 3]) + v) * d * 1000.0
    u[offset_index] = 1.0
    return u


def motion_words(prob: TrialProblem) -> list[str]:
    """Why a trial's motion leaves something unobservable (empty when its motion is rich)."""
    rv = prob.body_rotation_axes()
    out = []
    if len(rv) >= 2:
        u, s, vt = np.linalg.svd(rv, full_matrices=False)
        if s[0] > 0 and s[1] < 0.1 * s[0]:
            axis = vt[0]
            which = "the body vertical" if abs(axis[2]) > 0.9 else "one body axis"
            out.append(f"trial {prob.trial} rotates about one axis only ({which}): the camera's position along "
                       "that axis is not observable; rotation about another axis "
                       "(tilting over bumps: roll and pitch) makes it observable")
    if steady_arc(prob) is not None:
        out.append(f"trial {prob.trial} drives a steady arc (constant speed and turn rate): a clock offset "
                   "looks like a turn of the camera mount; changes of speed or turn rate make it observable")
    return out


def observe(sol: Solution, probs: list[TrialProblem], weak: float) -> Observability:
    """Observable directions, the final correction and the standard errors of :func:`solve`'s estimate."""
    trials = [p.trial for p in probs]
    names = parameter_names(trials)
    N = len(sol.x)
    f = np.flatnonzero(sol.free)
    S = _goal(len(probs))[f]
    Hs = sol.H[np.ix_(f, f)] * np.outer(S, S)
    lam, V = np.linalg.eigh(Hs)
    lam = np.maximum(lam, 0.0)
    reps = sol.replicas[:, f]
    m = len(reps)
    C = (m - 1) / m * (reps - reps.mean(0)).T @ (reps - reps.mean(0)) if m > 1 else np.zeros((len(f), len(f)))
    Cs = C / np.outer(S, S)
    top = lam.max() if len(lam) else 0.0
    if top <= 0:
        raise CtemError(f"trial(s) {', '.join(trials)}: the frames do not constrain the calibration at all (no depth "
                        "agreement changes with it); record the rig turning and tilting, with changes of speed")
    strong = lam >= STRONG * top
    kappa = np.median([V[:, k] @ Cs @ V[:, k] * lam[k] for k in np.flatnonzero(strong)])
    kappa = max(float(kappa), 1.0)
    se = np.sqrt(kappa / np.maximum(lam, top * 1e-15))
    weak_dirs = se > weak
    if np.all(weak_dirs):
        raise CtemError(f"trial(s) {', '.join(trials)}: too little motion for anything to be observable (best "
                        f"standard error {se.min():.1f} goals); record the rig turning about the vertical, tilting "
                        "over bumps (roll and pitch) and changing speed")
    def split(held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(observable, unobservable) orthonormal bases (goal units) with ``held`` (columns) unobservable."""
        if held.shape[1] == 0:
            return np.eye(len(f)), np.zeros((len(f), 0))
        U, sv, _ = np.linalg.svd(held, full_matrices=True)
        r = int(np.sum(sv > 1e-9))
        return U[:, r:], U[:, :r]

    def jackknife(Vo: np.ndarray) -> np.ndarray:
        rep_o = (reps / S) @ Vo @ Vo.T * S
        return np.sqrt((m - 1) / m * np.sum((rep_o - rep_o.mean(0)) ** 2, 0)) if m > 1 else np.full(len(f), np.nan)

    # a steady arc's offset-and-mount direction is held whatever its noise says (it is exactly degenerate)
    arcs = []
    for j, p in enumerate(probs):
        twist = steady_arc(p)
        if twist is not None and sol.free[6 + j]:
            u = arc_direction(twist, p.T0, 6 + j, N)[f] / S
            arcs.append((p.trial, u / np.linalg.norm(u)))
    held = np.concatenate([V[:, weak_dirs]] + [u[:, None] for _, u in arcs], 1)
    Vo, Vn = split(held)
    jk = jackknife(Vo)
    # a parameter whose own standard error exceeds `weak` goals is held at the prior too
    share = np.sum(Vn**2, axis=1)
    loose = [k for k in range(len(f)) if share[k] <= MIXED and jk[k] / S[k] > weak]
    if loose:
        held = np.concatenate([held, np.eye(len(f))[:, loose]], 1)
        Vo, Vn = split(held)
        if Vo.shape[1] == 0:
            raise CtemError(f"trial(s) {', '.join(trials)}: too little motion for anything to be observable; record "
                            "the rig turning about the vertical, tilting over bumps (roll and pitch) and changing "
                            "speed")
        loose_words = [f"{names[f[k]]} (standard error {jk[k]:.2f} {_unit(f[k], len(probs))}, above {weak:g} times its "
                       "goal: kept at the prior)" for k in loose]
        jk = jackknife(Vo)
    else:
        loose_words = []
    xs = sol.x[f] / S
    x = np.zeros(N)
    x[f] = (Vo @ (Vo.T @ xs)) * S
    share = np.sum(Vn**2, axis=1) if Vn.size else np.zeros(len(f))
    observable = [False] * N
    stderr: list[float | None] = [None] * N
    for k, i in enumerate(f):
        observable[i] = bool(share[k] <= MIXED)
        stderr[i] = float(jk[k]) if observable[i] else None
    directions = []
    for k in np.flatnonzero(weak_dirs):
        v = V[:, k] / np.max(np.abs(V[:, k]))
        parts = [(abs(v[j]), names[f[j]], v[j]) for j in range(len(f)) if abs(v[j]) >= 0.2]
        parts.sort(reverse=True)
        if len(parts) == 1:
            text = parts[0][1]
        else:
            text = "a combination of " + ", ".join(f"{n} ({c:+.2f})" for _, n, c in parts)
        directions.append(f"{text} (standard error {se[k]:.0f} goals: kept at the prior)")
    for trial, u in arcs:
        v = u / np.max(np.abs(u))
        parts = sorted(((abs(v[j]), names[f[j]], v[j]) for j in range(len(f)) if abs(v[j]) >= 0.2), reverse=True)
        directions.append("a combination of " + ", ".join(f"{n} ({c:+.2f})" for _, n, c in parts)
                          + f" (trial {trial}'s steady arc cannot tell them apart: kept at the prior)")
    directions += loose_words
    if directions:
        for p in probs:
            directions.extend(motion_words(p))
    basis = np.zeros((N, Vo.shape[1]))
    basis[f] = S[:, None] * Vo
    return Observability(x, stderr, observable, directions, sorted(float(s) for s in se), basis)


def with_solution(obs: Observability, sol: Solution) -> Observability:
    """The observability of a first solve with the estimate and the jackknife standard errors of a second one
    made in its observable subspace only (the unobservable directions held at the prior)."""
    reps = sol.replicas
    m = len(reps)
    jk = np.sqrt((m - 1) / m * np.sum((reps - reps.mean(0)) ** 2, 0)) if m > 1 else np.full(len(sol.x), np.nan)
    stderr = [float(jk[i]) if obs.observable[i] else None for i in range(len(sol.x))]
    return Observability(sol.x.copy(), stderr, obs.observable, obs.directions, obs.spectrum, obs.basis)


def estimate(probs: list[TrialProblem], params) -> tuple[Solution, Observability]:
    """Solve, find what is observable, and where something is not, solve again with it held at the prior."""
    check_motion(probs)
    sol = solve(probs, params)
    obs = observe(sol, probs, params.weak)
    if obs.directions:
        sol = solve(probs, params, basis=obs.basis, start=obs.x)
        obs = with_solution(obs, sol)
    return sol, obs


__all__ = ["ARC_SPREAD", "MIXED", "STRONG", "Observability", "arc_direction", "estimate", "motion_words", "observe",
           "parameter_names", "steady_arc", "with_solution"]
