"""The parameters of ``ctem calibrate``, each with its default, check and documentation (defined once)."""

from __future__ import annotations

from dataclasses import dataclass

from ctem.stage import ParamError, Params, param


@dataclass(frozen=True)
class CalibrateParams(Params):
    """How ``ctem calibrate`` estimates the camera-to-body extrinsic and the clock offset (see
    :mod:`ctem.labels.calibrate`)."""

    extrinsic: bool = param(True, "Estimate T_body_camera (6 degrees of freedom).")
    clock: bool = param(True, "Estimate the clock offset (one per trial).")
    search_mm: float = param(50.0, "The extrinsic's translation is searched within +- this many mm of the prior.",
                             gt=0)
    search_deg: float = param(5.0, "The extrinsic's rotation is searched within +- this many degrees of the prior.",
                              gt=0, le=45)
    search_s: float = param(0.2, "The clock offset is searched within +- this many seconds of the stored one.",
                            gt=0, le=2)
    max_dt: float = param(1.0, "Largest time between the frames of a pair, s.", gt=0)
    points: int = param(2000, "Depth pixels sampled per frame (and as many for the photometric term).", ge=50)
    max_pairs: int = param(150, "Frame pairs used at most per trial (evenly spread).", ge=1)
    max_frames: int = param(60, "Frames used at most per trial (evenly spread).", ge=3)
    registration: bool = param(True, "Estimate the depth stream's registration error (a rotation about the colour "
                               "camera's x and y; needs the photometric term): it keeps the sensor's misregistration "
                               "out of the extrinsic. Reported, never stored.")
    photometric: float = param(1.0, "Weight of the photometric (colour) term against the depth term; 0: depth "
                               "only.", ge=0)
    iterations: int = param(30, "Levenberg-Marquardt iterations at most.", ge=1)
    jackknife: int = param(10, "Blocks of frames per trial left out one at a time for the standard errors.", ge=2)
    weak: float = param(5.0, "A direction is unobservable where its standard error exceeds this many times its "
                        "goal (1 mm, 0.05 degree, 2 ms): its value stays the prior.", gt=0)
    smooth: bool = param(True, "Smooth the mocap's sample noise first (as estimate-clock-offset does).")
    seed: int = param(0, "Seed of the pixel sampling (same seed, same estimate).", ge=0)

    def cross_check(self) -> None:
        if not (self.extrinsic or self.clock):
            raise ParamError("extrinsic", "or clock must be estimated (both are off)")


__all__ = ["CalibrateParams"]
