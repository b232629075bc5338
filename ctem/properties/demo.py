"""The terrain-property part of ``ctem demo``: fit, predict a few frames, score and plot the routes."""

from __future__ import annotations

from pathlib import Path

from ctem.properties.evaluate import evaluate_routes
from ctem.properties.fit_collection import PROPERTIES_FILE, fit_properties
from ctem.properties.params import PredictParams, RouteParams
from ctem.properties.predict import predict_properties


def demo_properties(
    collection: Path | str,
    checkpoint: Path | str,
    out: Path | str,
    lookahead: float = 15.0,
    frames_every: int = 10,
    device: str = "cpu",
    overwrite: bool = False,
) -> dict:
    """Run fit-properties, predict-properties and evaluate-routes on ``collection`` with ``checkpoint``.

    Writes ``out/fit`` (properties.json, Fig. 12), ``out/maps`` (maps.h5 and Fig. 13 pictures of every
    ``frames_every``-th frame) and ``out/routes`` (routes.json, Fig. 14). ``lookahead`` is generous by
    default: the synthetic rig's camera first sees the ground about 0.6 m ahead of the wheels, which the
    rover covers in 3-12 s at its 0.05-0.2 m/s. Returns the three reports: {"properties": FitReport, "maps":
    PredictReport, "routes": RouteReport}.
    """
    out = Path(out)
    table = fit_properties(collection, out / "fit", overwrite=overwrite)
    props = out / "fit" / PROPERTIES_FILE
    maps = predict_properties(collection, checkpoint, props, out / "maps", overwrite=overwrite,
                              params=PredictParams(every=frames_every, pictures=4, device=device))
    routes = evaluate_routes(collection, checkpoint, props, out=out / "routes", overwrite=overwrite,
                             params=RouteParams(lookahead=lookahead, every=max(1, frames_every // 2), device=device))
    return {"properties": table, "maps": maps, "routes": routes}
