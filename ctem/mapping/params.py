"""The parameters of ``ctem map`` (:class:`MapParams`), each with its default, check and documentation."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ctem.stage import ParamError, Params, param

SOURCES = ("labels", "ground_truth", "predictions")
"""Where the per-pixel classes come from: propagated labels (weighted by their confidence PNGs), the synthetic
ground truth (weight 1), or a network's predictions (``ctem predict-properties`` on the collection, weight 1)."""
GROUNDS = ("auto", "world", "poses", "fit")
"""How the ground plane (the map's z axis, "up") is found; see :mod:`ctem.mapping.ground`."""
MAX_CELLS = 100_000_000
"""The largest grid ``ctem map`` makes (cells); a finer cell over the same ground is an error."""


@dataclass(frozen=True)
class MapParams(Params):
    """How ``ctem map`` fuses a trial's frames into a top-down terrain map (see :mod:`ctem.mapping`)."""

    source: str = param("labels", "Per-pixel classes from: labels (propagated, weighted by their confidence), "
                        "ground_truth (synthetic data) or predictions (the maps.h5 of ctem predict-properties on "
                        "this collection, given by predictions).", choices=SOURCES)
    predictions: Path | None = param(None, "Output folder (or its maps.h5) of ctem predict-properties run on the "
                                     "collection: the network's arg-max class per pixel (source predictions).",
                                     optional=True)
    cell: float = param(0.02, "Cell size of the map in metres (square cells).", gt=0)
    max_range: float = param(6.0, "Metres of z-depth beyond which pixels are not mapped (the depth camera's "
                             "reliable range); it also bounds the grid around the camera's path.", gt=0)
    properties: Path | None = param(None, "properties.json of ctem fit-properties: adds the per-cell N and phi "
                                    "mixture (mean and std, the paper's eq. 7-9).", optional=True)
    ground: str = param("auto", "Ground plane: world (world z is up, the yard's), poses (up = the mean body z axis "
                        "of the mocap poses), fit (a plane fitted to the depth points) or auto (world when the "
                        "poses' mean body z axis is within 10 deg of world z, else fit).", choices=GROUNDS)
    reject_mixed: bool = param(True, "Leave out mixed (flying) depth pixels, lying between two surfaces of their "
                               "5x5 neighbourhood (as propagate-labels does): they belong to neither.")
    pictures: bool = param(True, "Draw the PNG pictures (classes, height, N, phi, uncertainty, observations).")
    every: int = param(1, "Map every n-th frame of the source.", ge=1)
    workers: int = param(1, "Local worker processes (one trial each); the bytes do not depend on it.", ge=1,
                         record=False)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)

    def cross_check(self) -> None:
        if self.source == "predictions" and self.predictions is None:
            raise ParamError("predictions", "must name the output of ctem predict-properties for source "
                                            "predictions")
        if self.source != "predictions" and self.predictions is not None:
            raise ParamError("predictions", f"is only read with source predictions, not {self.source}")
        if int(self.every) != self.every:
            raise ParamError("every", f"must be a whole number, got {self.every}")
        for name in ("predictions", "properties"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, Path(value))
        object.__setattr__(self, "cell", float(self.cell))
        object.__setattr__(self, "max_range", float(self.max_range))
        object.__setattr__(self, "every", int(self.every))


__all__ = ["GROUNDS", "MAX_CELLS", "MapParams", "SOURCES"]
