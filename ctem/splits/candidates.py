"""Near-duplicate pairs across trials without comparing all pairs: a nearest-neighbour index proposes, the exact
block SSIM (:mod:`ctem.splits.similarity`) decides.

Each thumbnail gets a small descriptor whose Euclidean distances follow the block SSIM. Per 8x8 block of the
thumbnail (mean ``mu``, variance ``var``, centred pixels ``c``) it holds

* ``asinh(mu * sqrt(2 / C1)) / sqrt(2)``: its squared difference between two blocks is about the block's
  ``1 - luminance`` term ``(mu_a - mu_b)^2 / (mu_a^2 + mu_b^2 + C1)`` (the transform that makes that term a
  squared distance);
* ``c / sqrt(2 var + C2)`` averaged over 2x2 pixels (a 4x4 image, scaled by 1/4): the mean squared difference of
  the unaveraged values is about the block's ``1 - contrast-structure`` term
  ``(var_a + var_b - 2 cov_ab) / (var_a + var_b + C2)``, and averaging only shortens a distance;

all divided by sqrt(blocks). So the squared distance of two descriptors is about the mean over blocks of
``(1 - l) + (1 - cs)``, which is about ``1 - SSIM``: on yard frames and their noisy, brightened and shifted copies
the full-resolution ratio lies in [0.84, 1.0] (``tools/bench_splits.py``). The descriptors are projected on
their first :data:`DIMS` principal axes and put in a k-d tree (:class:`scipy.spatial.cKDTree`); each thumbnail
proposes its :data:`NEIGHBOURS` nearest others in the projection that are closer than
``r = sqrt(MARGIN * (1 - threshold))`` (an orthogonal projection never lengthens a distance, so a pair within r
stays within r); a proposal of two different groups (trials) whose whole descriptors are within r is a
candidate, and the exact test keeps the candidates above ``threshold``. A true pair is missed only where the
descriptor distance exceeds ``r`` (not seen: the ratio is <= 1.0 and MARGIN is 1.5) or where NEIGHBOURS
thumbnails nearer in the projection are none of them within ``r`` in the whole descriptor while the true partner
lies further out (not seen either). A crowd of near-copies (one view in many trials) does not hide pairs: a
thumbnail whose farthest proposal is still within ``r`` in the whole descriptor asks again for twice as many
neighbours, until its farthest is not (a crowd of m near-copies costs the m^2 pairs it holds, which are true
pairs). The recall measured against all pairs is in ``tests/test_candidates.py`` and ``tools/bench_splits.py``.

Cost: n log n for the tree and its queries, about n NEIGHBOURS proposals (more only inside crowds of
near-copies), and the exact test on the candidates (about as many as the true pairs). Memory: linear in n (the
descriptors, 3.3 KB a thumbnail, their 16-d projection and the proposals; the thumbnails themselves are only
read, and may be any sequence). Same input, same output.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from ctem.splits.similarity import BLOCK, C1, C2, THUMB_SHAPE, similarity_matrix

DIMS = 16  #: principal axes the descriptors are projected on
MARGIN = 1.5  #: search radius^2 = MARGIN * (1 - threshold); the measured distance^2 / (1 - SSIM) is <= 1.0
SUB = 4  #: a block's structure is kept as SUB x SUB averages
PCA_SAMPLE = 4000  #: at most this many descriptors (evenly spaced) fit the principal axes
NEIGHBOURS = 32  #: nearest neighbours (in the projection) each thumbnail proposes
_CHUNK = 4096


def descriptors(thumbs: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    """(n, 48, 64) thumbnails (a sequence of (48, 64) or one array) -> (n, blocks * (1 + SUB^2)) float32
    descriptors (see the module docstring); computed in chunks, so a list of thumbnails is never stacked whole."""
    h, w = THUMB_SHAPE
    nb = (h // BLOCK) * (w // BLOCK)
    q = BLOCK // SUB
    out = np.empty((len(thumbs), nb * (1 + SUB * SUB)), np.float32)
    for i in range(0, len(thumbs), _CHUNK):
        t = np.asarray(thumbs[i:i + _CHUNK], np.float32)
        if t.ndim != 3 or t.shape[1:] != THUMB_SHAPE:
            raise ValueError(f"thumbnails must be (n, {h}, {w}), got {t.shape}")
        n = len(t)
        b = t.reshape(n, h // BLOCK, BLOCK, w // BLOCK, BLOCK).transpose(0, 1, 3, 2, 4).reshape(n, nb, BLOCK, BLOCK)
        mu = b.mean(axis=(2, 3))
        c = b - mu[..., None, None]
        var = (c * c).mean(axis=(2, 3))
        lum = np.arcsinh(mu * np.float32(np.sqrt(2.0 / C1))) / np.float32(np.sqrt(2.0))
        z = c / np.sqrt(2 * var + np.float32(C2))[..., None, None]
        z = z.reshape(n, nb, SUB, q, SUB, q).mean(axis=(3, 5)) / np.float32(SUB)
        out[i:i + n, :nb] = lum
        out[i:i + n, nb:] = z.reshape(n, nb * SUB * SUB)
    out /= np.float32(np.sqrt(nb))
    return out


def _orthonormal(y: np.ndarray) -> np.ndarray:
    """Orthonormal columns spanning (d, m) ``y``, through the small m x m Gram matrix (cheaper here than QR)."""
    w, v = np.linalg.eigh(y.T @ y)
    keep = w > w.max() * 1e-12
    return y @ (v[:, keep] / np.sqrt(w[keep]))


def project(desc: np.ndarray, dims: int = DIMS) -> np.ndarray:
    """(n, d) descriptors -> (n, k) float64 coordinates on their first k <= min(dims, d, n) principal axes (fitted
    on at most :data:`PCA_SAMPLE` evenly spaced rows; axes signed so that their largest component is positive;
    fewer axes where the sample spans fewer dimensions, one when it spans none)."""
    n, d = desc.shape
    k = max(1, min(dims, d, n))
    if n == 0:
        return np.zeros((0, k))
    step = max(1, -(-n // PCA_SAMPLE))
    sample = desc[::step].astype(np.float64)
    mean = sample.mean(axis=0)
    sample -= mean
    cov = sample.T @ sample
    # the k leading eigenvectors by subspace iteration (matrix products only: a full symmetric eigensolver costs
    # seconds on a busy machine, and any orthonormal axes keep distances from growing, so precision matters
    # only for how few candidates there are)
    basis = np.random.default_rng(0).standard_normal((d, min(d, k + 8)))
    for _ in range(8):
        basis = _orthonormal(cov @ basis)
        if basis.shape[1] == 0:  # all descriptors alike: any axis will do
            basis = np.eye(d, 1)
            break
    vals, small = np.linalg.eigh(basis.T @ cov @ basis)
    axes = (basis @ small)[:, np.argsort(vals)[::-1][:k]]
    k = axes.shape[1]  # the sample may span fewer than k dimensions (a few thumbnails)
    axes *= np.sign(axes[np.abs(axes).argmax(axis=0), np.arange(k)])
    out = np.empty((n, k))
    for i in range(0, n, _CHUNK):
        out[i:i + _CHUNK] = (desc[i:i + _CHUNK].astype(np.float64) - mean) @ axes
    return out


def _check(thumbs, groups, threshold: float) -> np.ndarray:
    groups = np.asarray(groups)
    if groups.shape != (len(thumbs),):
        raise ValueError(f"groups must be ({len(thumbs)},), got {groups.shape}")
    if not (np.isfinite(threshold) and 0 < threshold <= 1):
        raise ValueError(f"threshold must be in (0, 1], got {threshold!r}")
    return groups


def _within(desc: np.ndarray, pairs: np.ndarray, r2: float) -> np.ndarray:
    """(m,) whether each index pair's whole descriptors are within squared distance ``r2`` (chunked)."""
    keep = np.zeros(len(pairs), bool)
    for a in range(0, len(pairs), _CHUNK * 16):
        d = desc[pairs[a:a + _CHUNK * 16, 0]] - desc[pairs[a:a + _CHUNK * 16, 1]]
        keep[a:a + len(d)] = np.einsum("ij,ij->i", d, d) <= r2
    return keep


def _neighbours(points: np.ndarray, desc: np.ndarray, groups: np.ndarray, r2: float, k: int) -> np.ndarray:
    """(m, 2) sorted unique pairs i < j of different groups within squared distance ``r2`` in the whole
    descriptor ``desc``, among each point's ``k`` nearest others closer than ``sqrt(r2)`` in the projection
    ``points``; a point whose farthest proposal is within ``r2`` in the whole descriptor too (a crowd of
    near-copies) is asked again with twice the neighbours, until its farthest is not. Queried in chunks of rows,
    so the transient proposals stay a few MB whatever n."""
    n = len(points)
    tree = cKDTree(points)
    radius = float(np.sqrt(r2))
    parts = []
    for start in range(0, n, _CHUNK * 4):
        rows = np.arange(start, min(n, start + _CHUNK * 4))
        kk = min(k + 1, n)  # + 1: the point itself
        while len(rows):
            _, idx = tree.query(points[rows], k=kk, distance_upper_bound=radius)
            idx = idx.reshape(len(rows), kk)
            own = np.broadcast_to(rows[:, None], idx.shape)
            ok = (idx < n) & (idx != own)
            pairs = np.stack([own[ok], idx[ok]], axis=1).astype(np.int64)
            pairs = pairs[groups[pairs[:, 0]] != groups[pairs[:, 1]]]
            parts.append(pairs[_within(desc, pairs, r2)])
            if kk >= n:
                break
            last = idx[:, -1]
            full = np.flatnonzero(last < n)
            crowded = np.zeros(len(rows), bool)
            crowded[full] = _within(desc, np.stack([rows[full], last[full]], axis=1), r2)
            rows = rows[crowded]
            kk = min(2 * kk, n)
    pairs = np.concatenate(parts) if parts else np.zeros((0, 2), np.int64)
    pairs.sort(axis=1)
    return np.unique(pairs, axis=0)  # sorted by first, then second index


def candidate_pairs(thumbs: Sequence[np.ndarray] | np.ndarray, groups: Sequence | np.ndarray, *,
                    threshold: float = 0.95, dims: int = DIMS, margin: float = MARGIN,
                    neighbours: int = NEIGHBOURS) -> np.ndarray:
    """Pairs of thumbnails of different groups that may have a block SSIM above ``threshold``.

    ``thumbs``: n (48, 64) thumbnails (:func:`ctem.splits.similarity.thumbnail`); ``groups``: (n,) the group
    (trial) of each, any comparable values. Returns an (m, 2) int64 array of index pairs ``i < j`` with
    ``groups[i] != groups[j]``, sorted. The pairs above the threshold (up to the index's recall, see the module
    docstring) and a few more: :func:`exact_similarity` decides.
    """
    groups = _check(thumbs, groups, threshold)
    if len(thumbs) < 2 or threshold >= 1.0:
        return np.zeros((0, 2), np.int64)
    desc = descriptors(thumbs)
    # the whole descriptor's distance: still never above 1 - SSIM
    return _neighbours(project(desc, dims), desc, groups, margin * (1.0 - threshold), neighbours)


def exact_similarity(thumbs: Sequence[np.ndarray] | np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(m,) block SSIM (:func:`ctem.splits.similarity.similarity_matrix`) of each index pair of ``pairs`` (m, 2)
    (sorted by first index, as :func:`candidate_pairs` gives them: one call per distinct first index)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    out = np.empty(len(pairs))
    if len(pairs) == 0:
        return out
    starts = np.flatnonzero(np.r_[True, pairs[1:, 0] != pairs[:-1, 0]])
    for a, b in zip(starts, np.r_[starts[1:], len(pairs)], strict=True):
        i = int(pairs[a, 0])
        others = np.stack([np.asarray(thumbs[int(j)]) for j in pairs[a:b, 1]])
        out[a:b] = similarity_matrix(np.asarray(thumbs[i])[None], others)[0]
    return out


def near_duplicate_pairs(thumbs: Sequence[np.ndarray] | np.ndarray, groups: Sequence | np.ndarray, *,
                         threshold: float = 0.95, dims: int = DIMS, margin: float = MARGIN,
                         neighbours: int = NEIGHBOURS) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of thumbnails of different groups whose block SSIM is above ``threshold``, found through
    :func:`candidate_pairs` and decided by the exact test. Returns ``(pairs, similarity)``: (m, 2) int64 index
    pairs ``i < j`` sorted, and their (m,) block SSIM."""
    cand = candidate_pairs(thumbs, groups, threshold=threshold, dims=dims, margin=margin, neighbours=neighbours)
    sim = exact_similarity(thumbs, cand)
    keep = sim > threshold
    return cand[keep], sim[keep]


__all__ = ["DIMS", "MARGIN", "candidate_pairs", "descriptors", "exact_similarity", "near_duplicate_pairs",
           "project"]
