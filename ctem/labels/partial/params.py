"""The parameters of partial labels, each with its default, check and documentation (defined once)."""

from __future__ import annotations

from dataclasses import dataclass

from ctem.io.layout import LABEL_SOURCES
from ctem.labels.shapes import SHAPE_TYPES
from ctem.stage import ParamError, Params, param


def _whole(name: str, value: float) -> int:
    if int(value) != value:
        raise ParamError(name, f"must be a whole number, got {value}")
    return int(value)


@dataclass(frozen=True)
class PartialParams(Params):
    """How ``ctem make-partial`` draws partial labels (see :mod:`ctem.labels.partial`)."""

    source: str = param("labels", "Label folder to cut from: labels (propagated, with confidence), ground_truth or "
                        "annotations.", choices=LABEL_SOURCES)
    coverage: tuple[float, float] = param((0.05, 0.30), "(low, high) fraction of each frame to label.", ge=0, le=1)
    margin: int = param(8, "Pixels kept clear of other classes, unknown pixels and the frame border.", ge=0)
    min_margin: int = param(3, "Smallest margin of a small region: a region too small for the full margin (inradius "
                            "under 2 x margin, e.g. a far rock) keeps the pixels at least half its inradius from its "
                            "edge, and at least this many, instead of vanishing; equal to margin: a fixed margin.",
                            ge=1)
    shapes: tuple[str, ...] = param(SHAPE_TYPES, "Shape types to draw.", choices=SHAPE_TYPES)
    per_class: bool = param(False, "Every class in a frame's definitive areas gets at least one shape.")
    confidence_threshold: float = param(0.9, "Minimum confidence of a definitive pixel (source labels).", ge=0, le=1)
    seed: int = param(0, "Random seed (same seed, same output).", ge=0)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)

    @property
    def smallest_margin(self) -> int:
        """The margin of the smallest region that still keeps a pixel: a frame has a definitive pixel exactly when
        one lies this far from every edge."""
        return min(self.margin, self.min_margin)

    def cross_check(self) -> None:
        if not isinstance(self.coverage, tuple) or len(self.coverage) != 2:
            raise ParamError("coverage", f"must be (low, high), got {self.coverage!r}")
        lo, hi = (float(c) for c in self.coverage)
        if not lo <= hi or hi <= 0.0:
            raise ParamError("coverage", f"must have low <= high and high > 0, got {lo:g}:{hi:g}")
        shapes = (self.shapes,) if isinstance(self.shapes, str) else tuple(self.shapes)
        if not shapes:
            raise ParamError("shapes", f"must name at least one of {', '.join(SHAPE_TYPES)}")
        for name, value in (("coverage", (lo, hi)), ("margin", _whole("margin", self.margin)),
                            ("min_margin", _whole("min_margin", self.min_margin)), ("shapes", shapes),
                            ("per_class", bool(self.per_class)),
                            ("confidence_threshold", float(self.confidence_threshold)),
                            ("seed", _whole("seed", self.seed))):
            object.__setattr__(self, name, value)


__all__ = ["PartialParams"]
