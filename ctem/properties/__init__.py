"""Terrain properties from semantics: per-class Gaussian fits of wheel estimates (eq. 4-5), the
probability-weighted mixture per pixel (eq. 7-9, corrected variance) and route metrics (section V.C)."""

from ctem.properties.fit import ClassFit, fit_classes, fit_gaussian
from ctem.properties.mixture import mixture, mixture_coverage
from ctem.properties.routes import (
    DEFINITIONS,
    FULL_SCALE,
    PAPER,
    RouteScore,
    full_scale_error,
    interval_coverage,
    score_route,
)

__all__ = [
    "DEFINITIONS",
    "FULL_SCALE",
    "PAPER",
    "ClassFit",
    "RouteScore",
    "fit_classes",
    "fit_gaussian",
    "full_scale_error",
    "interval_coverage",
    "mixture",
    "mixture_coverage",
    "score_route",
]
