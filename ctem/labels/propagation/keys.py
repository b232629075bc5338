"""Key frames: which keys label a target (:func:`select_keys`), and a key prepared for lookups
(:class:`KeyFrame`: its label, its depth with small holes filled, and per-pixel flags)."""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ctem.labels.edges import label_edges
from ctem.labels.propagation.pixels import fill_depth, mixed_pixels, to_gray

HOLE_RADIUS = 0.02
"""Radius of the key-hole interpolation, as a share of the image width."""
HOLE_SUPPORT = 0.25
"""Least share of valid pixels in the interpolation window for a key hole to be filled."""

FLAG_EDGE, FLAG_FILLED, FLAG_UNLABELLED = 4, 8, 16
"""Key pixel flags: on an edge of the annotation, depth interpolated, annotation 255. Multiples of 4, so that
``flags + residual step`` (0-3) indexes :func:`ctem.labels.propagation.warp.vote_table`."""


def select_keys(target: int, keys: Sequence[int], window: int, max_keys: int) -> list[int]:
    """The key frames that label ``target``: sorted list (``[target]`` for a key frame itself).

    ``keys`` sorted ascending. Candidates lie within ``window`` frames; the nearest before and the nearest
    after are taken first (``max_keys`` = 1: the nearer of the two, the earlier on a tie), then the nearest
    remaining ones, up to ``max_keys``.
    """
    i = bisect.bisect_left(keys, target)
    if i < len(keys) and keys[i] == target:
        return [target]
    lo = bisect.bisect_left(keys, target - window)
    hi = bisect.bisect_right(keys, target + window)
    before = list(keys[lo:i])[::-1]  # nearest first
    after = list(keys[i:hi])
    firsts = ([before[0]] if before else []) + ([after[0]] if after else [])
    firsts.sort(key=lambda k: (abs(k - target), k))
    chosen = firsts[:max_keys]
    rest = sorted(before[1:] + after[1:] + firsts[max_keys:], key=lambda k: (abs(k - target), k))
    chosen += rest[: max_keys - len(chosen)]
    return sorted(chosen)


def hole_radius(width: int) -> int:
    """The key-hole interpolation radius in pixels for frames ``width`` pixels wide."""
    return max(1, int(round(HOLE_RADIUS * width)))


def fill_holes(depth: np.ndarray, radius: int) -> np.ndarray:
    """(H, W) float32 depth with its holes (0) filled where the surroundings allow, 0 elsewhere.

    Inverse depth (linear in the pixel coordinates on a plane) is averaged over the valid pixels of a
    symmetric tent window of half-width ``2 * radius`` (normalised convolution: exact for planes when the
    valid pixels lie symmetrically around the hole); holes with less than ``HOLE_SUPPORT`` valid pixels in
    the window stay 0. Valid pixels keep their depth.
    """
    valid = depth > 0
    inv = np.where(valid, np.float32(1.0) / np.where(valid, depth, np.float32(1.0)), np.float32(0.0))
    w = valid.astype(np.float32)
    k = (2 * radius + 1, 2 * radius + 1)
    num, den = inv, w
    for _ in range(2):  # box twice = tent
        num = cv2.boxFilter(num, -1, k, borderType=cv2.BORDER_CONSTANT)
        den = cv2.boxFilter(den, -1, k, borderType=cv2.BORDER_CONSTANT)
    ok = ~valid & (den >= HOLE_SUPPORT) & (num > 0)
    out = depth.astype(np.float32, copy=True)
    out[ok] = den[ok] / num[ok]
    return out


@dataclass
class KeyFrame:
    """An annotated key frame, ready for lookups (flat arrays of H*W pixels): ``label_flat`` uint8,
    ``depth`` float32 metres with small holes filled (0 = none), ``flags`` uint8 (FLAG_EDGE: a 4-neighbour
    has another label; FLAG_FILLED: the depth was interpolated; FLAG_UNLABELLED: annotation 255), and
    ``T_world_camera`` (4, 4). ``label`` is the (H, W) annotation itself."""

    index: int
    label: np.ndarray
    label_flat: np.ndarray
    depth: np.ndarray
    flags: np.ndarray
    T_world_camera: np.ndarray
    color: np.ndarray | None = None
    """(H, W, 3) uint8 RGB image of the key (for residual alignment), or None."""
    gray: np.ndarray | None = None
    """(H, W) uint8 grey of ``color`` (made once, for every target's residual alignment), or None."""

    def __post_init__(self) -> None:
        if self.color is not None and self.gray is None:
            self.gray = to_gray(self.color)
        self._measured: np.ndarray | None = None

    @property
    def measured_depth(self) -> np.ndarray:
        """(H*W,) float32 ``depth`` where measured, 0 where filled or none (made once, for every target)."""
        if self._measured is None:  # two threads may both make it: the same values either way
            self._measured = np.where((self.flags & FLAG_FILLED) == 0, self.depth, np.float32(0.0))
        return self._measured

    @classmethod
    def build(cls, index: int, label: np.ndarray, depth: np.ndarray, T_world_camera: np.ndarray,
              color: np.ndarray | None = None, depth_tol: float | None = None, fill_all: bool = False) -> KeyFrame:
        """The key prepared for lookups; ``color`` (H, W, 3) RGB is kept for residual alignment;
        ``depth_tol`` given: its mixed pixels (:func:`ctem.labels.propagation.pixels.mixed_pixels`) lose
        their depth and stay without (a target pixel landing there gets no vote from this key). Small holes are
        filled from their neighbours (:func:`fill_holes`); ``fill_all`` (``fill="flow"``) fills every other hole
        too (push-pull, :func:`ctem.labels.propagation.pixels.fill_depth`), flagged as filled either way."""
        depth = np.ascontiguousarray(depth, np.float32)
        mixed = mixed_pixels(depth, depth_tol) if depth_tol is not None else None
        if mixed is not None:
            depth = np.where(mixed, np.float32(0.0), depth)
        filled = fill_holes(depth, hole_radius(depth.shape[1]))
        if fill_all:
            filled = fill_depth(filled)
        if mixed is not None:
            filled[mixed] = 0.0
        flags = np.zeros(label.shape, np.uint8)
        flags[label_edges(label)] |= FLAG_EDGE
        flags[(depth <= 0) & (filled > 0)] |= FLAG_FILLED
        flags[label == 255] |= FLAG_UNLABELLED
        color = None if color is None else np.ascontiguousarray(color, np.uint8)
        return cls(index, label, label.ravel().copy(), filled.ravel(), flags.ravel(),
                   np.asarray(T_world_camera, np.float64), color)


__all__ = ["FLAG_EDGE", "FLAG_FILLED", "FLAG_UNLABELLED", "HOLE_RADIUS", "HOLE_SUPPORT", "KeyFrame", "fill_holes",
           "hole_radius", "select_keys"]
