"""The parameters of the terrain-property stages: ``ctem fit-properties`` (:class:`FitParams`),
``ctem predict-properties`` (:class:`PredictParams`) and ``ctem evaluate-routes`` (:class:`RouteParams`), and
the in-situ estimation settings they share (:class:`InSituConfig`). A light module: the command line reads
its options here without loading the estimators or the network."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ctem.io.layout import LABEL_SOURCES
from ctem.stage import Params, param
from ctem.terramech.wheel import SoilParams

AUTO = "auto"
"""The label source that picks the first of :data:`ctem.io.layout.LABEL_SOURCES` a trial has frames in."""


@dataclass(frozen=True)
class InSituConfig(Params):
    """Settings of the in-situ estimation (all written into properties.json)."""

    min_sinkage: float = param(1e-3, "Metres; below it N is unobservable (bedrock sinks micrometres).", ge=0)
    min_rim_speed: float = param(0.02, "m/s of r_s omega; slower wheels have no defined slip.", ge=0)
    min_speed: float = param(0.01, "m/s of ground speed; slower is not driving forward.")
    speed_window: float = param(0.3, "Seconds: least-squares window of the contact point's velocity from mocap.",
                                gt=0)
    steady_window: float = param(0.5, "Seconds: window of the steady-state filter.", gt=0)
    max_accel: float = param(0.1, "m/s^2: largest acceleration of a steady sample.", gt=0)
    junction_margin: float = param(0.15, "Metres of travel kept away from a change of terrain class.", ge=0)
    max_pose_gap: float = param(0.1, "Seconds: a longer gap between mocap samples leaves the stamps in it "
                                "without pose.", gt=0)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class FitParams(Params):
    """``ctem fit-properties``: which labels give the class under the wheel, how many samples make a fit."""

    label_source: str = param(AUTO, "Label folder for the class under the wheel: auto, labels, annotations or "
                              "ground_truth (auto: the first that has frames).", choices=(AUTO, *LABEL_SOURCES))
    min_samples: int = param(30, "Fewer usable samples: the class map's values.", ge=2)
    insitu: InSituConfig = param(dataclasses.MISSING, "In-situ estimation settings.",
                                 default_factory=InSituConfig)
    soil: SoilParams = param(dataclasses.MISSING, "Non-dominant soil parameters, fixed while N and phi are "
                             "estimated (Table III).", default_factory=SoilParams)


@dataclass(frozen=True)
class PredictParams(Params):
    """``ctem predict-properties``: which images, how many pictures, on which device."""

    every: int = param(1, "Predict every N-th image or frame.", ge=1)
    pictures: int = param(8, "Fig. 13 pictures for up to this many images.", ge=0)
    device: str = param("cpu", "cpu, cuda or auto.", record=False)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)


@dataclass(frozen=True)
class RouteParams(Params):
    """``ctem evaluate-routes``: how far ahead the route is scored, which frames, on which device."""

    lookahead: float = param(3.0, "Seconds of the route ahead to score per frame.", gt=0)
    every: int = param(1, "Use every N-th frame.", ge=1)
    device: str = param("cpu", "cpu, cuda or auto.", record=False)
    insitu: InSituConfig = param(dataclasses.MISSING, "In-situ estimation settings.",
                                 default_factory=InSituConfig)


__all__ = ["AUTO", "FitParams", "InSituConfig", "PredictParams", "RouteParams"]
