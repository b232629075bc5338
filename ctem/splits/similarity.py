"""A cheap image similarity for finding near-duplicate frames: block SSIM of a small grey thumbnail.

An image is turned into a thumbnail of :data:`THUMB_SHAPE` (grey, ITU-R BT.601 weights, area-averaged,
values in [0, 1]) whatever its size or aspect, and the thumbnail is cut into non-overlapping
:data:`BLOCK` x :data:`BLOCK` blocks. The similarity of two images is the mean over blocks of the SSIM index
(Wang et al. 2004) of the corresponding blocks::

    SSIM = (2 mu_a mu_b + C1) (2 cov_ab + C2) / ((mu_a^2 + mu_b^2 + C1) (var_a + var_b + C2))

with population (co)variances, C1 = (0.01)^2 and C2 = (0.03)^2 (data range 1). It is 1 for identical
images and falls towards 0 (or below) for unrelated ones. Non-overlapping blocks (instead of the usual
sliding Gaussian window) make the similarity of all pairs of two sets a few matrix products
(:func:`similarity_matrix`), which ``ctem validate`` needs to look for near-duplicates across splits.
"""

from __future__ import annotations

import cv2
import numpy as np

THUMB_SHAPE = (48, 64)  #: (H, W) of the grey thumbnail
BLOCK = 8  #: block side in thumbnail pixels
C1 = 0.01**2
C2 = 0.03**2
DESCRIPTION = (f"mean SSIM over {BLOCK}x{BLOCK} blocks of a {THUMB_SHAPE[1]}x{THUMB_SHAPE[0]} (WxH) grey "
               f"thumbnail, C1=0.01^2, C2=0.03^2")


def thumbnail(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (48, 64) float64 grey thumbnail in [0, 1]."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"thumbnail needs an (H, W, 3) image, got {rgb.shape}")
    grey = rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32) / np.float32(255.0)
    small = cv2.resize(grey, (THUMB_SHAPE[1], THUMB_SHAPE[0]), interpolation=cv2.INTER_AREA)
    return small.astype(np.float64)


def _blocks(thumbs: np.ndarray) -> np.ndarray:
    """(n, 48, 64) -> (n, B, BLOCK*BLOCK) pixels per block."""
    n, h, w = thumbs.shape
    if (h, w) != THUMB_SHAPE:
        raise ValueError(f"thumbnails must be {THUMB_SHAPE}, got {(h, w)}")
    b = thumbs.reshape(n, h // BLOCK, BLOCK, w // BLOCK, BLOCK).transpose(0, 1, 3, 2, 4)
    return b.reshape(n, (h // BLOCK) * (w // BLOCK), BLOCK * BLOCK)


def similarity(a: np.ndarray, b: np.ndarray) -> float:
    """Block SSIM of two (48, 64) thumbnails (see the module docstring)."""
    return float(similarity_matrix(a[None], b[None])[0, 0])


def similarity_matrix(a: np.ndarray, b: np.ndarray, chunk: int = 128) -> np.ndarray:
    """(na, nb) block SSIM of every thumbnail of ``a`` (na, 48, 64) against every one of ``b`` (nb, 48, 64).

    Computed in float32 (within 1e-6 of a float64 evaluation), chunked to bound memory.
    """
    f32 = np.float32
    out = np.empty((len(a), len(b)), np.float64)
    if len(a) == 0 or len(b) == 0:
        return out
    ba, bb = _blocks(np.asarray(a)).astype(f32), _blocks(np.asarray(b)).astype(f32)
    p = ba.shape[2]
    mu_a, mu_b = ba.mean(axis=2), bb.mean(axis=2)  # (n, B)
    ca, cb = ba - mu_a[..., None], bb - mu_b[..., None]
    var_a, var_b = (ca**2).mean(axis=2).T, (cb**2).mean(axis=2).T  # (B, n)
    ca_t = np.ascontiguousarray(ca.transpose(1, 0, 2))  # (B, na, p)
    cb_t = np.ascontiguousarray((cb * f32(2.0 / p)).transpose(1, 2, 0))  # (B, p, nb), scaled: products = 2 cov
    mu_a, mu_b = mu_a.T, mu_b.T
    for i in range(0, len(a), chunk):
        sl = slice(i, i + chunk)
        ma, va = mu_a[:, sl, None], var_a[:, sl, None]
        mb, vb = mu_b[:, None, :], var_b[:, None, :]
        s = np.matmul(ca_t[:, sl], cb_t)  # (B, chunk, nb): 2 cov
        s += f32(C2)
        lum = 2 * ma * mb
        lum += f32(C1)
        s *= lum
        den = ma**2 + mb**2
        den += f32(C1)
        den2 = va + vb
        den2 += f32(C2)
        den *= den2
        s /= den
        out[sl] = s.mean(axis=0, dtype=np.float64)
    return out
