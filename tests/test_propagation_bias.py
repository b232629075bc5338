"""The warp's smooth depth bias (ctem.labels.propagation.bias): estimated from the frame's own correspondences,
clipped to one tolerance, blind to occluders and to pixels without measured depth."""

import numpy as np
import pytest

from ctem.labels.propagation.bias import BIAS_CELL, BIAS_STRIDE, depth_bias


def _frame(H=96, W=128):
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    return u, v, np.full((H, W), 2.0, np.float32)  # an identity correspondence, a wall 2 m from the key


def test_a_uniform_offset_is_found_and_an_occluder_does_not_move_it():
    x, y, z_key = _frame()
    key = z_key * np.float32(1.02)  # the key measures 2 % farther everywhere (a pose error along the axis)...
    key[20:60, 30:70] = 1.2  # ... and an occluder in front, 40 % nearer: no evidence of a bias
    measured = np.ones_like(z_key, bool)
    b = depth_bias(z_key, x, y, key, measured, 0.03)
    assert b.shape == z_key.shape and b.dtype == np.float32
    assert np.allclose(b, 0.02, atol=1e-6)
    # the test after the correction: the wall passes within a tenth of the tolerance, the occluder still fails
    r = key / (z_key * (1 + b)) - 1
    assert np.abs(r[70:, :]).max() < 0.003 and np.abs(r[20:60, 30:70]).min() > 0.3


def test_a_bias_beyond_the_tolerance_is_clipped_and_a_gradient_followed():
    x, y, z_key = _frame()
    measured = np.ones_like(z_key, bool)
    assert np.allclose(depth_bias(z_key, x, y, z_key * np.float32(1.10), measured, 0.03), 0.03)
    assert np.allclose(depth_bias(z_key, x, y, z_key * np.float32(0.90), measured, 0.03), -0.03)
    tilt = np.float32(1.0) + np.float32(0.02) * (x / x.max() - np.float32(0.5))  # -1 % at the left, +1 % right
    b = depth_bias(z_key, x, y, z_key * tilt, measured, 0.03)
    centres = slice(BIAS_CELL // 2, None, BIAS_CELL)
    assert np.allclose(b[centres, centres], (tilt - 1)[centres, centres], atol=2e-3)
    assert np.all(np.diff(b[48, BIAS_CELL // 2:-BIAS_CELL // 2]) >= -1e-7)  # it rises from left to right


def test_no_evidence_gives_no_bias():
    x, y, z_key = _frame()
    key = z_key * np.float32(1.02)
    assert not depth_bias(z_key, x, y, key, np.zeros_like(z_key, bool), 0.03).any()  # no measured target depth
    assert not depth_bias(z_key, x, y, np.zeros_like(key), np.ones_like(z_key, bool), 0.03).any()  # no key depth
    gone = np.full_like(x, np.nan)  # no correspondence anywhere
    assert not depth_bias(z_key, gone, gone, key, np.ones_like(z_key, bool), 0.03).any()


@pytest.mark.parametrize("share", [0.05, 0.5])
def test_a_cell_needs_a_tenth_of_its_pixels_as_evidence(share):
    x, y, z_key = _frame(BIAS_CELL, BIAS_CELL)
    measured = np.zeros_like(z_key, bool)
    measured.ravel()[: int(share * measured.size)] = True
    b = depth_bias(z_key, x, y, z_key * np.float32(1.02), measured, 0.03)
    assert np.allclose(b, 0.02 if share >= 0.1 else 0.0, atol=1e-6)


def test_each_cell_is_the_median_of_its_evidence():
    """Noisy residuals and holes, odd and even counts: at each cell centre the bias is np.nanmedian of the cell's
    residuals within BIAS_LOOSE (at every BIAS_STRIDE-th pixel of every BIAS_STRIDE-th row), computed here cell by
    cell."""
    rng = np.random.default_rng(4)
    H, W = 3 * BIAS_CELL, 4 * BIAS_CELL
    x, y, z_key = _frame(H, W)
    key = z_key * (np.float32(1) + rng.normal(0, 0.01, (H, W)).astype(np.float32))
    key[rng.random((H, W)) < 0.01] = 9.0  # outliers beyond BIAS_LOOSE: no evidence
    measured = rng.random((H, W)) < rng.uniform(0.2, 0.9, (H, W))
    b = depth_bias(z_key, x, y, key, measured, 1.0)  # a wide tolerance: nothing clipped
    r = np.where(measured & (np.abs(key / z_key - 1) < 0.15), key / z_key - 1, np.nan)
    c = BIAS_CELL
    for i in range(H // c):
        for j in range(W // c):
            want = np.nanmedian(r[i * c:(i + 1) * c:BIAS_STRIDE, j * c:(j + 1) * c:BIAS_STRIDE])
            assert b[i * c + c // 2, j * c + c // 2] == pytest.approx(want, abs=2e-4), (i, j)
