"""The parameters of label propagation, each with its default, check and documentation (defined once)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ctem.stage import ParamError, Params, param

FILLS = ("none", "splat")
AUTO = "auto"
"""``time_offset="auto"``: estimate the clock offset first (:mod:`ctem.labels.clock`), without storing it."""


def time_offset_value(name: str, value: Any) -> float | str | None:
    """``None``, a finite number of seconds (or its text) or ``"auto"`` (any case); raise :class:`ParamError`."""
    if value is None:
        return None
    if isinstance(value, str):
        text = value.strip()
        if text.lower() == AUTO:
            return AUTO
        try:
            value = float(text)
        except ValueError:
            raise ParamError(name, f"must be seconds (a number) or {AUTO}, got {text!r}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(name, f"must be seconds (a number) or {AUTO}, got {value!r}")
    if not math.isfinite(value):
        raise ParamError(name, f"must be a finite number, got {value}")
    return float(value)


@dataclass(frozen=True)
class PropagationParams(Params):
    """How ``ctem propagate-labels`` labels every frame from the key frames (see :mod:`ctem.labels.propagation`)."""

    window: int = param(20, "Use key frames at most this many frames away.", ge=1)
    max_keys: int = param(2, "Key frames fused per target (nearest before and after first).", ge=1)
    depth_tol: float = param(0.03, "Relative depth tolerance of the visibility test.", gt=0, lt=1)
    fill: str = param("none", "none, or splat: fill pixels without depth by splatting key points.", choices=FILLS)
    time_offset: float | str | None = param(
        None, "Clock offset for the poses, seconds (mocap = camera + offset), or auto (estimate it first, as "
        "ctem estimate-clock-offset); default: the recording's.", optional=True)
    pose_smoothing: float = param(
        0.2, "Half-window (s) of the fit that denoises the mocap at each frame; 0 = plain interpolation.", ge=0, le=1)
    workers: int = param(1, "Processes (frames are split into chunks).", ge=1, record=False)

    def cross_check(self) -> None:
        object.__setattr__(self, "time_offset", time_offset_value("time_offset", self.time_offset))


__all__ = ["AUTO", "FILLS", "PropagationParams", "time_offset_value"]
