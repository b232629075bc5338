"""The parameters of the clock-offset estimate, each with its default, check and documentation (defined once)."""

from __future__ import annotations

from dataclasses import dataclass

from ctem.stage import Params, param


@dataclass(frozen=True)
class ClockOffsetParams(Params):
    """How ``ctem estimate-clock-offset`` searches (see :mod:`ctem.labels.clock`)."""

    search: float = param(0.2, "Search +- this many seconds around the stored offset.", ge=1e-4)
    max_dt: float = param(1.0, "Largest time between the frames of a pair, s.", ge=1e-6)
    points: int = param(3000, "Depth pixels sampled per frame.", ge=10)
    max_pairs: int = param(120, "Frame pairs used at most (evenly spread).", ge=1)
    max_frames: int = param(60, "Frames used at most (evenly spread).", ge=3)
    smooth: bool = param(True, "Smooth the mocap's sample noise first.")
    seed: int = param(0, "Seed of the pixel sampling (same seed, same estimate).", ge=0)


__all__ = ["ClockOffsetParams"]
