"""Frame selection within a trial: thin out frames that add little (the camera barely moved, or the image
is nearly the same as the last kept one).

Walking through the candidate frames in order, the first is kept; a later frame is

* dropped as *still* unless the camera moved at least ``min_translation`` metres **or** turned at least
  ``min_rotation`` degrees since the last kept frame (camera poses ``T_world_camera`` of the recording);
* otherwise dropped as *similar* if its block SSIM (:mod:`ctem.splits.similarity`) with the last kept frame
  exceeds ``max_similarity``;
* otherwise kept.

``min_translation = min_rotation = 0`` switches the pose test off, ``max_similarity = 1`` the image test.
Frames without poses (image-only trials of ``ctem import-images``) pass ``poses=None``: the image test alone
thins them, and none is dropped as still.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ctem.splits.similarity import similarity


@dataclass
class Selection:
    """The outcome of :func:`select_frames` for one trial."""

    kept: list[int] = field(default_factory=list)
    thumbs: list[np.ndarray] = field(default_factory=list)  #: (48, 64) thumbnail per kept frame
    dropped_still: list[int] = field(default_factory=list)
    dropped_similar: list[int] = field(default_factory=list)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle in degrees of the relative rotation ``R_a^T R_b`` of two (3, 3) rotations."""
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def select_frames(
    frames: Sequence[int],
    poses: np.ndarray | None,
    thumb_of: Callable[[int], np.ndarray],
    min_translation: float,
    min_rotation: float,
    max_similarity: float,
) -> Selection:
    """Thin the candidate ``frames`` (sorted indices) with their ``poses`` (n, 4, 4) ``T_world_camera``, or
    by image similarity alone when ``poses`` is None (no pose test; ``dropped_still`` stays empty).

    ``thumb_of(frame)`` returns the frame's (48, 64) thumbnail; it is called only for frames that pass
    the pose test.
    """
    if poses is not None:
        poses = np.asarray(poses, np.float64)
        if poses.shape != (len(frames), 4, 4):
            raise ValueError(f"poses must be ({len(frames)}, 4, 4), got {poses.shape}")
    sel = Selection()
    last = None
    for k, f in enumerate(frames):
        if last is None:
            sel.kept.append(int(f))
            sel.thumbs.append(thumb_of(int(f)))
            last = k
            continue
        if poses is not None:
            moved = float(np.linalg.norm(poses[k, :3, 3] - poses[last, :3, 3]))
            turned = rotation_angle_deg(poses[last, :3, :3], poses[k, :3, :3])
            if moved < min_translation and turned < min_rotation:
                sel.dropped_still.append(int(f))
                continue
        thumb = thumb_of(int(f))
        if similarity(thumb, sel.thumbs[-1]) > max_similarity:
            sel.dropped_similar.append(int(f))
            continue
        sel.kept.append(int(f))
        sel.thumbs.append(thumb)
        last = k
    return sel
