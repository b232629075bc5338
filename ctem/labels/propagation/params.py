"""The parameters of label propagation, each with its default, check and documentation (defined once)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ctem.stage import ParamError, Params, param

FILLS = ("flow", "none", "splat")
RESIDUAL_RESOLUTIONS = ("full", "half")
AUTO = "auto"
"""``time_offset="auto"``: estimate the clock offset first (:mod:`ctem.labels.clock`), without storing it."""


def seconds_or_auto(name: str, value: Any, *, ge: float | None = None, le: float | None = None) -> float | str:
    """A finite number of seconds (or its text), in [ge, le] where given, or ``"auto"`` (any case); raise
    :class:`ParamError` naming ``name``."""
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
    if ge is not None and value < ge:
        raise ParamError(name, f"must be >= {ge:g}, got {value:g}")
    if le is not None and value > le:
        raise ParamError(name, f"must be <= {le:g}, got {value:g}")
    return float(value)


def time_offset_value(name: str, value: Any) -> float | str | None:
    """``None`` (the recording's offset), seconds or ``"auto"``."""
    return None if value is None else seconds_or_auto(name, value)


def pose_smoothing_value(name: str, value: Any) -> float | str:
    """A half-window in [0, 1] s or ``"auto"``."""
    return seconds_or_auto(name, value, ge=0, le=1)


@dataclass(frozen=True)
class PropagationParams(Params):
    """How ``ctem propagate-labels`` labels every frame from the key frames (see :mod:`ctem.labels.propagation`)."""

    window: int = param(20, "Use key frames at most this many frames away.", ge=1)
    max_keys: int = param(2, "Key frames fused per target (nearest before and after first).", ge=1)
    depth_tol: float = param(0.03, "Relative depth tolerance of the visibility test.", gt=0, lt=1)
    fill: str = param("flow", "Pixels without depth: flow (a depth completed from the key's points and the "
                      "frame's own depth, then corrected as the others; confidence 0.05-0.45), splat (by splatting "
                      "key points) or none (unknown).", choices=FILLS)
    time_offset: float | str | None = param(
        None, "Clock offset for the poses, seconds (mocap = camera + offset), or auto (estimate it first, as "
        "ctem estimate-clock-offset); default: the recording's.", optional=True)
    pose_smoothing: float | str = param(
        AUTO, "Half-window (s) of the fit that denoises the mocap at each frame, 0 = plain interpolation, or auto "
        "(chosen from the pose stream by cross-validation).", ge=0, le=1)
    residual_align: bool = param(True, "Correct each correspondence by the small residual motion (DIS flow) "
                                 "between the warped key image and the target image.")
    residual_resolution: str = param(
        "half", "Finest scale of the residual flow: half (then a full-resolution search among the neighbours' "
        "correspondences) or full (four times the flow's cost; on 7-Scenes 0.1-0.2 points of agreement more).",
        choices=RESIDUAL_RESOLUTIONS)
    pose_refine: bool = param(True, "Where the images disagree with a key's relative pose, correct it (a RANSAC "
                              "fit to a coarse flow initialised with the geometry), kept where more points and the "
                              "images agree with it.")
    reject_mixed: bool = param(True, "Give no label to mixed ('flying') pixels between two surfaces, and use none "
                               "of a key's (a local depth range beyond MIXED_RANGE times the depth tolerance).")
    complete: int = param(0, "Label the pixels no key labels from their labelled neighbours in the image, up to "
                          "this many pixels away, where those are of one class and of like colour (confidence "
                          "0.05; needs the images: residual alignment on); 0 = off.", ge=0, le=256)
    workers: int = param(1, "Processes (frames are split into chunks).", ge=1, record=False)
    threads: int = param(2, "Threads of each process that compute frames side by side (the labels do not depend on "
                         "it).", ge=1, le=64, record=False)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)

    def cross_check(self) -> None:
        object.__setattr__(self, "time_offset", time_offset_value("time_offset", self.time_offset))
        object.__setattr__(self, "pose_smoothing", pose_smoothing_value("pose_smoothing", self.pose_smoothing))
        if self.complete and not self.residual_align:
            raise ParamError("complete", "needs the images, as residual alignment does: turn residual alignment on "
                             "or completion off")


__all__ = ["AUTO", "FILLS", "RESIDUAL_RESOLUTIONS", "PropagationParams", "pose_smoothing_value", "time_offset_value"]
