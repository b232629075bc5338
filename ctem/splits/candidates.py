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
near-copies), and the exact test on the candidates (about as many as the true pairs). Memory: by default linear
in n (the descriptors, 3.3 KB a thumbnail, their 16-d projection and the proposals; the thumbnails themselves are
only read, and may be any sequence). With ``scratch`` (a folder) the descriptors are written to a file there
chunk by chunk, and with the thumbnails in a :class:`DiskRows` (a file read through :class:`numpy.memmap`) only
the 16-d projections (128 bytes a thumbnail) and the pairs stay in memory, besides transients of a few MB that
do not grow with n: how ``ctem build-splits`` and ``ctem validate`` call it. Same input, same output.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ctem.splits.similarity import BLOCK, C1, C2, THUMB_SHAPE, similarity_matrix

DIMS = 16  #: principal axes the descriptors are projected on
MARGIN = 1.5  #: search radius^2 = MARGIN * (1 - threshold); the measured distance^2 / (1 - SSIM) is <= 1.0
SUB = 4  #: a block's structure is kept as SUB x SUB averages
PCA_SAMPLE = 4000  #: at most this many descriptors (evenly spaced) fit the principal axes
NEIGHBOURS = 32  #: nearest neighbours (in the projection) each thumbnail proposes
_CHUNK = 4096
_DESC_CHUNK = 512  #: thumbnails whose descriptors are computed at once (their temporaries: about 30 MB)
_PAIR_CHUNK = 1024  #: pairs whose descriptors are read at once (a few MB, whatever n)
_THUMB_PAIRS = 256  #: about this many pairs' thumbnails are read at once by the exact test (a few MB)


class DiskRows:
    """An append-only (n, *row) array of float32 rows in a file (a scratch store, e.g. the thumbnails or the
    descriptors of a whole collection): :meth:`append` writes rows, indexing (an int, a slice, an integer array)
    reads copies through a :class:`numpy.memmap` opened for that read and closed after it, so neither the rows
    written nor the pages read stay in this process's memory; only what one read returns does. A view
    (:meth:`view`) reads the rows of an index array, in its order. The file is the caller's to remove (keep it in
    a temporary folder)."""

    def __init__(self, path: Path | str, row: tuple[int, ...], *, _rows: np.ndarray | None = None,
                 _n: int = 0) -> None:
        self.path = Path(path)
        self.row = tuple(int(v) for v in row)
        self._rows = _rows  # a view's row numbers in the file
        self._n = _n
        if _rows is None and not self.path.exists():
            self.path.touch()

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self), *self.row)

    def __len__(self) -> int:
        return self._n if self._rows is None else len(self._rows)

    def append(self, rows: np.ndarray | Sequence[np.ndarray]) -> None:
        """Write (k, *row) rows (or a sequence of rows) at the end."""
        if self._rows is not None:
            raise ValueError("a view of the rows cannot be appended to")
        a = np.ascontiguousarray(np.asarray(rows, np.float32)).reshape(-1, *self.row)
        with open(self.path, "ab") as f:
            f.write(a.tobytes())
        self._n += len(a)

    def view(self, rows: np.ndarray | Sequence[int]) -> DiskRows:
        """The rows ``rows`` (indices of this store) as a store of their own (read only)."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        base = np.arange(self._n) if self._rows is None else self._rows
        return DiskRows(self.path, self.row, _rows=base[rows], _n=self._n if self._rows is None else 0)

    def _read(self, rows: np.ndarray | slice) -> np.ndarray:
        n = self._n if self._rows is None else int(self._rows.max(initial=-1)) + 1
        if n == 0:
            return np.zeros((0, *self.row), np.float32)
        mm = np.memmap(self.path, np.float32, "r", shape=(n, *self.row))
        try:
            return np.array(mm[rows])  # a copy: the mapping goes with ``mm``
        finally:
            del mm

    def __getitem__(self, key: int | slice | np.ndarray | Sequence[int]) -> np.ndarray:
        if isinstance(key, (int, np.integer)):
            i = int(key)
            if not -len(self) <= i < len(self):
                raise IndexError(f"row {i} of {len(self)}")
            i %= len(self)
            j = i if self._rows is None else int(self._rows[i])
            size = int(np.prod(self.row)) * 4
            fd = os.open(self.path, os.O_RDONLY)
            try:
                return np.frombuffer(os.pread(fd, size, j * size), np.float32).reshape(self.row).copy()
            finally:
                os.close(fd)
        if isinstance(key, slice):
            if self._rows is None:
                start, stop, step = key.indices(len(self))
                return self._read(slice(start, stop, step)) if stop > start else np.zeros((0, *self.row),
                                                                                         np.float32)
            return self._read(self._rows[key])
        idx = np.asarray(key, np.int64).reshape(-1)
        return self._read(idx if self._rows is None else self._rows[idx])


@contextmanager
def scratch_rows(row: tuple[int, ...] = THUMB_SHAPE, name: str = "thumbs") -> Iterator[DiskRows]:
    """An empty :class:`DiskRows` in a temporary folder of the system's (``TMPDIR``), removed with everything in
    it (the descriptors :func:`candidate_pairs` writes beside it with ``scratch=store.path.parent``) on exit."""
    with tempfile.TemporaryDirectory(prefix="ctem-splits-") as folder:
        yield DiskRows(Path(folder) / f"{name}.f32", row)


def _descriptor_chunks(thumbs: Sequence[np.ndarray] | np.ndarray) -> Iterator[np.ndarray]:
    """The descriptors of :func:`descriptors`, :data:`_DESC_CHUNK` thumbnails at a time."""
    h, w = THUMB_SHAPE
    nb = (h // BLOCK) * (w // BLOCK)
    q = BLOCK // SUB
    for i in range(0, len(thumbs), _DESC_CHUNK):
        t = np.asarray(thumbs[i:i + _DESC_CHUNK], np.float32)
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
        out = np.empty((n, nb * (1 + SUB * SUB)), np.float32)
        out[:, :nb] = lum
        out[:, nb:] = z.reshape(n, nb * SUB * SUB)
        out /= np.float32(np.sqrt(nb))
        yield out


def descriptors(thumbs: Sequence[np.ndarray] | np.ndarray, out: DiskRows | None = None) -> np.ndarray | DiskRows:
    """(n, 48, 64) thumbnails (a sequence of (48, 64), one array, or a :class:`DiskRows`) -> (n, blocks *
    (1 + SUB^2)) float32 descriptors (see the module docstring); computed in chunks, so a list of thumbnails is
    never stacked whole. With ``out`` (an empty :class:`DiskRows` of rows (blocks * (1 + SUB^2),)) they are
    appended to it chunk by chunk and ``out`` is returned: nothing of size n stays in memory."""
    d = _descriptor_size()
    if out is not None:
        if len(out) or out.row != (d,):
            raise ValueError(f"out must be an empty store of ({d},) rows")
        for chunk in _descriptor_chunks(thumbs):
            out.append(chunk)
        return out
    res = np.empty((len(thumbs), d), np.float32)
    i = 0
    for chunk in _descriptor_chunks(thumbs):
        res[i:i + len(chunk)] = chunk
        i += len(chunk)
    return res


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
    picked = np.arange(0, n, step)
    sample = np.empty((len(picked), d))
    for i in range(0, len(picked), _CHUNK // 4):  # read in pieces: the same rows as desc[::step]
        sample[i:i + _CHUNK // 4] = desc[picked[i:i + _CHUNK // 4]]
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
        rows = desc[i:i + _CHUNK].astype(np.float64)
        rows -= mean
        out[i:i + _CHUNK] = rows @ axes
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
    for a in range(0, len(pairs), _PAIR_CHUNK):
        d = desc[pairs[a:a + _PAIR_CHUNK, 0]] - desc[pairs[a:a + _PAIR_CHUNK, 1]]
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
    for start in range(0, n, _CHUNK):
        rows = np.arange(start, min(n, start + _CHUNK))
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


def candidate_pairs(thumbs: Sequence[np.ndarray] | np.ndarray | DiskRows, groups: Sequence | np.ndarray, *,
                    threshold: float = 0.95, dims: int = DIMS, margin: float = MARGIN,
                    neighbours: int = NEIGHBOURS, scratch: Path | str | None = None) -> np.ndarray:
    """Pairs of thumbnails of different groups that may have a block SSIM above ``threshold``.

    ``thumbs``: n (48, 64) thumbnails (:func:`ctem.splits.similarity.thumbnail`: a sequence, an array or a
    :class:`DiskRows`); ``groups``: (n,) the group (trial) of each, any comparable values. Returns an (m, 2)
    int64 array of index pairs ``i < j`` with ``groups[i] != groups[j]``, sorted. The pairs above the threshold
    (up to the index's recall, see the module docstring) and a few more: :func:`exact_similarity` decides.
    ``scratch``: an existing folder where the descriptors are kept on disk (a file the call removes) instead of
    in memory, so that only their 16-d projection (128 bytes a thumbnail) and the pairs are held; same result.
    """
    groups = _check(thumbs, groups, threshold)
    if len(thumbs) < 2 or threshold >= 1.0:
        return np.zeros((0, 2), np.int64)
    if scratch is None:
        desc = descriptors(thumbs)
        # the whole descriptor's distance: still never above 1 - SSIM
        return _neighbours(project(desc, dims), desc, groups, margin * (1.0 - threshold), neighbours)
    path = Path(scratch) / f"descriptors-{os.getpid()}-{id(groups):x}.f32"
    try:
        store = descriptors(thumbs, DiskRows(path, (_descriptor_size(),)))
        return _neighbours(project(store, dims), store, groups, margin * (1.0 - threshold), neighbours)
    finally:
        path.unlink(missing_ok=True)


def _descriptor_size() -> int:
    h, w = THUMB_SHAPE
    return (h // BLOCK) * (w // BLOCK) * (1 + SUB * SUB)


def exact_similarity(thumbs: Sequence[np.ndarray] | np.ndarray | DiskRows, pairs: np.ndarray) -> np.ndarray:
    """(m,) block SSIM (:func:`ctem.splits.similarity.similarity_matrix`) of each index pair of ``pairs`` (m, 2)
    (sorted by first index, as :func:`candidate_pairs` gives them: one call per distinct first index). From a
    :class:`DiskRows` the thumbnails of about :data:`_THUMB_PAIRS` pairs are read at a time."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    out = np.empty(len(pairs))
    if len(pairs) == 0:
        return out
    starts = np.flatnonzero(np.r_[True, pairs[1:, 0] != pairs[:-1, 0]])
    ends = np.r_[starts[1:], len(pairs)]
    if not isinstance(thumbs, DiskRows):
        for a, b in zip(starts, ends, strict=True):
            i = int(pairs[a, 0])
            others = np.stack([np.asarray(thumbs[int(j)]) for j in pairs[a:b, 1]])
            out[a:b] = similarity_matrix(np.asarray(thumbs[i])[None], others)[0]
        return out
    g = 0
    while g < len(starts):  # whole runs of one first index, about _THUMB_PAIRS pairs a read
        h = max(g + 1, int(np.searchsorted(ends, starts[g] + _THUMB_PAIRS, side="right")))
        lo, hi = int(starts[g]), int(ends[h - 1])
        need, inv = np.unique(pairs[lo:hi], return_inverse=True)
        inv = inv.reshape(-1, 2)
        rows = thumbs[need]
        for a, b in zip(starts[g:h].tolist(), ends[g:h].tolist(), strict=True):
            out[a:b] = similarity_matrix(rows[inv[a - lo, 0]][None], rows[inv[a - lo:b - lo, 1]])[0]
        g = h
    return out


def near_duplicate_pairs(thumbs: Sequence[np.ndarray] | np.ndarray | DiskRows, groups: Sequence | np.ndarray, *,
                         threshold: float = 0.95, dims: int = DIMS, margin: float = MARGIN,
                         neighbours: int = NEIGHBOURS, scratch: Path | str | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of thumbnails of different groups whose block SSIM is above ``threshold``, found through
    :func:`candidate_pairs` and decided by the exact test. Returns ``(pairs, similarity)``: (m, 2) int64 index
    pairs ``i < j`` sorted, and their (m,) block SSIM. ``scratch``: see :func:`candidate_pairs` (with thumbnails
    in a :class:`DiskRows`, only the projections and the pairs stay in memory)."""
    cand = candidate_pairs(thumbs, groups, threshold=threshold, dims=dims, margin=margin, neighbours=neighbours,
                           scratch=scratch)
    sim = exact_similarity(thumbs, cand)
    keep = sim > threshold
    return cand[keep], sim[keep]


__all__ = ["DIMS", "MARGIN", "DiskRows", "candidate_pairs", "descriptors", "exact_similarity", "near_duplicate_pairs",
           "project", "scratch_rows"]
