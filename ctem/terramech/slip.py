"""Wheel slip ratio (paper eq. 10): s = (r_s omega - v) / (r_s omega), clipped to [0, 1]."""

from __future__ import annotations

import numpy as np

from ctem.errors import CtemError
from ctem.terramech.model import _first_bad
from ctem.terramech.wheel import WheelParams


def slip(omega, velocity, wheel: WheelParams | None = None) -> np.ndarray:
    """Slip ratio of wheel speed omega (...) [rad/s] at ground speed velocity (...) [m/s], clipped to [0, 1].

    Slip is undefined where omega is zero: that, or a non-finite input, is a CtemError naming the first
    sample at fault (skip such samples first; ``ctem fit-properties`` counts them).
    """
    w = wheel or WheelParams()
    om, v = np.broadcast_arrays(np.asarray(omega, np.float64), np.asarray(velocity, np.float64))
    for name, a in (("omega", om), ("velocity", v)):
        bad = ~np.isfinite(a)
        if bad.any():
            raise CtemError(f"slip: {name} has {int(bad.sum())} non-finite value(s), first at {_first_bad(bad)}")
    zero = om == 0.0
    if zero.any():
        raise CtemError(
            f"slip: omega is zero at {int(zero.sum())} sample(s), first at {_first_bad(zero)}: slip is undefined"
        )
    rim = w.shear_radius * om
    return np.clip((rim - v) / rim, 0.0, 1.0)
