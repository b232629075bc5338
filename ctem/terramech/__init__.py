"""Terramechanics: the wheel-terrain forward model, the dominant-parameter estimator (eq. 6, corrected),
slip (eq. 10) and the steady-state filter. Vectorised over numpy arrays, SI units throughout
(m, Pa, N, N m, rad; friction angles in degrees where the name says so).
"""

from ctem.terramech.estimate import INVALID_REASONS, dominant_invalid, estimate_dominant
from ctem.terramech.model import entry_angles, forward, normal_stress, shear_displacement, solve_sinkage
from ctem.terramech.slip import slip
from ctem.terramech.steady import STEADY_REASONS, SteadyResult, steady_mask, window_slope
from ctem.terramech.wheel import TABLE_III_SOIL, TABLE_III_WHEEL, SoilParams, WheelParams

__all__ = [
    "INVALID_REASONS",
    "STEADY_REASONS",
    "TABLE_III_SOIL",
    "TABLE_III_WHEEL",
    "SoilParams",
    "SteadyResult",
    "WheelParams",
    "dominant_invalid",
    "entry_angles",
    "estimate_dominant",
    "forward",
    "normal_stress",
    "shear_displacement",
    "slip",
    "solve_sinkage",
    "steady_mask",
    "window_slope",
]
