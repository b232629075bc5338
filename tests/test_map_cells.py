"""The fuser's cell counting (``_cells_of``) is ``np.unique(row * cols + col, return_inverse=True)`` exactly, on the
bounding-box path (a frame's dense footprint) and on the sorting fallback (a few points spread over a fine grid)."""

from __future__ import annotations

import numpy as np
import pytest

from ctem.mapping.fuse import BOX_PER_POINT, _cells_of


@pytest.mark.parametrize("n, spread", [(50_000, 300), (40, 100_000), (1, 5)])
def test_cells_are_those_of_a_sort(n, spread):
    rng = np.random.default_rng(n)
    cols = 2 * spread + 7
    row = rng.integers(3, 3 + spread, n)
    col = rng.integers(5, 5 + spread, n)
    box = (row.max() - row.min() + 1) * (col.max() - col.min() + 1)
    assert (box > BOX_PER_POINT * n) == (spread == 100_000)  # both paths are taken
    cells, inv = _cells_of(row, col, cols)
    want, want_inv = np.unique(row * cols + col, return_inverse=True)
    assert np.array_equal(cells, want) and np.array_equal(inv, want_inv.ravel())
    assert cells.dtype == np.int64 and inv.dtype == np.int64
