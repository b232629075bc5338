"""Assignment of whole trials to the train / val / test splits.

Each trial brings ``images`` kept frames and ``class_pixels`` (K,) labelled pixels per class; some trials are
fixed to a split (the partially labelled ones to train, and any the caller names, a cross-validation's fold say);
when every trial is fixed there is one assignment (method ``fixed``). Every split gets at least one trial. Two costs:

* ratio error ``E = sum_s |n_s / N - r_s|`` (n_s images in split s, N all images, r_s the target ratios);
* class distance ``D = sum_s TV(q_s, q)``: the total-variation distance ``0.5 * ||q_s - q||_1`` of each
  split's class proportions q_s from the whole set's q.

The chosen assignment has the smallest D among those whose E is within ``slack`` of the smallest E that
is possible (exact ties are broken by the seed). Up to ``exhaustive_max`` free trials every assignment is
tried (3^m); beyond that a local search (single-trial moves and pairwise swaps, from a greedy start and
seeded random restarts) first minimises E, then D within the slack.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ctem.errors import CtemError

SPLITS = ("train", "val", "test")
EMPTY_PENALTY = 10.0  # added to E per empty split during the local search (E itself is at most 2)
_EPS = 1e-12


@dataclass(frozen=True)
class Unit:
    """A trial as the assignment sees it."""

    id: str
    images: int
    class_pixels: np.ndarray  # (K,) int
    fixed: str | None = None  # "train" for partially labelled trials


@dataclass(frozen=True)
class Assignment:
    splits: dict[str, str]  #: trial id -> split name
    ratio_error: float  #: E of the chosen assignment
    best_ratio_error: float  #: smallest E found
    class_distance: float  #: D of the chosen assignment
    method: str  #: "exhaustive", "local search", or "fixed" (every trial's split given)
    achieved: dict[str, float]  #: split -> share of the images


def _costs(counts: np.ndarray, cls: np.ndarray, ratios: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """counts (B, 3), cls (B, 3, K) -> E (B,) (with the empty-split penalty), D (B,)."""
    n = counts.sum(axis=1, keepdims=True)
    e = np.abs(counts / n - ratios[None]).sum(axis=1) + EMPTY_PENALTY * (counts <= 0).sum(axis=1)
    tot = cls.sum(axis=2, keepdims=True)
    qs = np.divide(cls, tot, out=np.zeros_like(cls), where=tot > 0)
    d = 0.5 * np.abs(qs - q[None, None]).sum(axis=2).sum(axis=1)
    return e, d


def assign_trials(
    units: Sequence[Unit],
    ratios: Sequence[float],
    seed: int = 0,
    slack: float = 0.01,
    exhaustive_max: int = 12,
    restarts: int = 12,
) -> Assignment:
    """Assign ``units`` to the three splits (see the module docstring)."""
    ratios_a = np.asarray(ratios, np.float64)
    fixed = [u for u in units if u.fixed is not None]
    free = [u for u in units if u.fixed is None]
    for u in fixed:
        if u.fixed not in SPLITS:
            raise CtemError(f"trial {u.id}: unknown split {u.fixed!r}")
    need = sum(1 for s in SPLITS if not any(u.fixed == s for u in fixed))
    if len(free) < need:
        raise CtemError(f"{len(units)} trial(s) ({len(fixed)} fixed to a split) cannot fill the {len(SPLITS)} splits: "
                        f"every split needs at least one whole trial")
    k = len(units[0].class_pixels)
    base_n = np.zeros(3)
    base_c = np.zeros((3, k))
    for u in fixed:
        s = SPLITS.index(u.fixed)
        base_n[s] += u.images
        base_c[s] += u.class_pixels
    n = np.array([u.images for u in free], np.float64)
    c = np.array([u.class_pixels for u in free], np.float64).reshape(len(free), k)
    total_c = base_c.sum(axis=0) + c.sum(axis=0)
    q = total_c / total_c.sum() if total_c.sum() > 0 else total_c
    rng = np.random.default_rng(seed)
    m = len(free)
    if m == 0:
        codes, method = (np.zeros(0, int), None), "fixed"
    elif m <= exhaustive_max:
        codes, method = _exhaustive(n, c, base_n, base_c, ratios_a, q, slack, rng), "exhaustive"
    else:
        codes, method = _local_search(n, c, base_n, base_c, ratios_a, q, slack, rng, restarts), "local search"
    code, e_best = codes
    onehot = np.eye(3)[code]  # (m, 3)
    counts = base_n + onehot.T @ n
    cls = base_c + onehot.T @ c
    e, d = _costs(counts[None], cls[None], ratios_a, q)
    e_best = e[0] if e_best is None else e_best  # fixed: the one assignment there is
    splits = {u.id: u.fixed for u in fixed}
    splits.update({u.id: SPLITS[int(s)] for u, s in zip(free, code, strict=True)})
    achieved = {s: float(counts[i] / counts.sum()) for i, s in enumerate(SPLITS)}
    return Assignment(dict(sorted(splits.items())), float(e[0]), float(e_best), float(d[0]), method, achieved)


def _exhaustive(n, c, base_n, base_c, ratios, q, slack, rng) -> tuple[np.ndarray, float]:
    m = len(n)
    codes = ((np.arange(3**m)[:, None] // (3 ** np.arange(m))[None]) % 3).astype(np.int8)  # (3^m, m)
    counts = np.tile(base_n, (len(codes), 1))
    for t in range(m):
        for s in range(3):
            counts[:, s] += n[t] * (codes[:, t] == s)
    feasible = np.all(counts > 0, axis=1)
    e = np.abs(counts / counts.sum(axis=1, keepdims=True) - ratios[None]).sum(axis=1)
    e[~feasible] = np.inf
    e_best = float(e.min())
    cand = np.flatnonzero(e <= e_best + slack + _EPS)
    onehot = np.eye(3)[codes[cand]]  # (B, m, 3)
    cls = base_c[None] + np.einsum("bms,mk->bsk", onehot, c)
    _, d = _costs(counts[cand], cls, ratios, q)
    ties = cand[d <= d.min() + _EPS]
    pick = ties[int(rng.integers(len(ties)))] if len(ties) > 1 else ties[0]
    return codes[pick].astype(int), e_best


def _neighbours(code: np.ndarray, n: np.ndarray, c: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
    """All single moves and pairwise swaps of ``code``: (changes, delta counts (B, 3), delta classes (B, 3, K))."""
    m = len(code)
    eye = np.eye(3)
    cur = eye[code]  # (m, 3)
    changes, dn, dc = [], [], []
    # moves: trial t to split s
    t_idx = np.repeat(np.arange(m), 3)
    s_idx = np.tile(np.arange(3), m)
    keep = s_idx != code[t_idx]
    t_idx, s_idx = t_idx[keep], s_idx[keep]
    delta = eye[s_idx] - cur[t_idx]  # (B, 3)
    changes += [((int(t), int(s)),) for t, s in zip(t_idx, s_idx, strict=True)]
    dn.append(delta * n[t_idx, None])
    dc.append(delta[:, :, None] * c[t_idx, None, :])
    # swaps of two trials in different splits
    i, j = np.triu_indices(m, 1)
    keep = code[i] != code[j]
    i, j = i[keep], j[keep]
    if len(i):
        delta = cur[j] - cur[i]  # trial i goes to j's split and vice versa
        changes += [((int(a), int(code[b])), (int(b), int(code[a]))) for a, b in zip(i, j, strict=True)]
        dn.append(delta * (n[i] - n[j])[:, None])
        dc.append(delta[:, :, None] * (c[i] - c[j])[:, None, :])
    return changes, np.concatenate(dn), np.concatenate(dc)


def _climb(code, n, c, base_n, base_c, ratios, q, objective: str, e_cap: float = np.inf) -> np.ndarray:
    code = code.copy()
    while True:
        onehot = np.eye(3)[code]
        counts = base_n + onehot.T @ n
        cls = base_c + onehot.T @ c
        e0, d0 = _costs(counts[None], cls[None], ratios, q)
        changes, dn, dc = _neighbours(code, n, c)
        e, d = _costs(counts[None] + dn, cls[None] + dc, ratios, q)
        if objective == "ratio":
            gain = e0[0] - e
        else:
            gain = np.where(e <= e_cap + _EPS, d0[0] - d, -np.inf)
        best = int(np.argmax(gain))
        if not gain[best] > _EPS:
            return code
        for t, s in changes[best]:
            code[t] = s


def _local_search(n, c, base_n, base_c, ratios, q, slack, rng, restarts) -> tuple[np.ndarray, float]:
    m = len(n)
    starts = []
    for r in range(restarts):
        order = np.argsort(-n, kind="stable") if r == 0 else rng.permutation(m)
        code = np.zeros(m, int)
        counts = base_n.copy()
        for t in order:  # greedy: the split furthest below its target share
            s = int(np.argmax(ratios * (counts.sum() + n[t]) - counts))
            code[t] = s
            counts[s] += n[t]
        starts.append(_climb(code, n, c, base_n, base_c, ratios, q, "ratio"))

    def cost(code):
        onehot = np.eye(3)[code]
        e, d = _costs((base_n + onehot.T @ n)[None], (base_c + onehot.T @ c)[None], ratios, q)
        return float(e[0]), float(d[0])

    e_best = min(cost(s)[0] for s in starts)
    best, best_d = None, np.inf
    for s in starts:
        if cost(s)[0] > e_best + slack + _EPS:
            continue
        s2 = _climb(s, n, c, base_n, base_c, ratios, q, "class", e_best + slack)
        d = cost(s2)[1]
        if d < best_d - _EPS:
            best, best_d = s2, d
    return best, e_best
