"""Parameters both ways: ``Params.from_json(p.to_json()) == p`` for every stage's parameters (issue 31), and
what ``from_json`` makes of a record that is not quite the parameters."""

from __future__ import annotations

import dataclasses
import importlib
import json
import pkgutil
from pathlib import Path

import pytest

import ctem
from ctem.stage import ParamError, Params

#: values of fields without a default where a value of the field's type would not do
REQUIRED = {"ImportRgbdParams": {"format": "tum"}}


def _required(cls: type[Params]) -> dict:
    """Values for the fields of ``cls`` that have no default: :data:`REQUIRED`'s, else one of the field's type."""
    import typing

    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
            continue
        if f.name in REQUIRED.get(cls.__name__, {}):
            out[f.name] = REQUIRED[cls.__name__][f.name]
        elif f.metadata.get("choices"):
            out[f.name] = f.metadata["choices"][0]
        else:
            kinds = (hints[f.name], *typing.get_args(hints[f.name]))
            kind = next(k for k in (Path, bool, int, float, str) if k in kinds)
            out[f.name] = {Path: Path(f"/data/{f.name}"), bool: False, int: 1, float: 1.0, str: "x"}[kind]
    return out


def _all_params() -> list[type[Params]]:
    for m in pkgutil.walk_packages(ctem.__path__, "ctem."):
        if not m.name.endswith("__main__"):
            importlib.import_module(m.name)
    out, todo = [], list(Params.__subclasses__())
    while todo:
        c = todo.pop()
        out.append(c)
        todo += c.__subclasses__()
    return sorted(out, key=lambda c: f"{c.__module__}.{c.__name__}")


PARAMS = _all_params()


def _others() -> list[Params]:
    """Instances away from the defaults: tuples, nested tuples, sizes, paths, builder options, nested parameters."""
    from ctem.io.importers.params import ImportRgbdParams
    from ctem.properties.params import FitParams, InSituConfig
    from ctem.seg.config import BenchmarkConfig, RunSettings, TrainConfig
    from ctem.seg.studies import StudiesParams
    from ctem.terramech.wheel import SoilParams

    return [
        TrainConfig(model="dabnet", options={"modules": [2, 4]}, epochs=3, size=(32, 48), lr=0.01, amp="off",
                    time_limit_s=12.5, workers=0, threads=1),
        BenchmarkConfig(models=("dabnet-lite", "enet"), study="partial-ratio", ratios=(0, 12.5, 100),
                        profile_size=(36, 64), note="toy"),
        RunSettings(size=(45, 80), ratios=(50,), fresh_process=False),
        StudiesParams(budget_minutes=0.5, size=(45, 80), studies=("table5", "fig11"), ratios=(), models=("enet",)),
        ImportRgbdParams(format="folder", calibration=Path("/somewhere/calibration.json")),
        FitParams(min_samples=5, insitu=InSituConfig(min_sinkage=0.002, speed_window=0.5),
                  soil=SoilParams(k_c=50e3, cohesion=2e3)),
    ]


def test_every_stage_has_its_parameters_found():
    names = {c.__name__ for c in PARAMS}
    assert {"TrainConfig", "BenchmarkConfig", "RunSettings", "StudiesParams", "PropagationParams", "SplitParams",
            "ReviewParams", "ReportParams", "SynthParams", "ImportRgbdParams", "FitParams"} <= names


@pytest.mark.parametrize("cls", PARAMS, ids=lambda c: c.__name__)
def test_defaults_round_trip_through_json_text(cls):
    p = cls(**_required(cls))
    text = json.dumps(p.to_json())  # as a file holds it
    assert cls.from_json(json.loads(text)) == p


@pytest.mark.parametrize("p", _others(), ids=lambda p: type(p).__name__)
def test_other_values_round_trip(p):
    back = type(p).from_json(json.loads(json.dumps(p.to_json())))
    assert back == p
    for f in dataclasses.fields(p):  # the same types, not only equal values: a path stays a path
        assert type(getattr(back, f.name)) is type(getattr(p, f.name)), f.name


def test_from_json_takes_defaults_changes_and_refuses_strangers():
    from ctem.seg.config import TrainConfig
    from ctem.seg.studies import StudiesParams

    # a field missing from an older file takes its default; the checks still run
    assert TrainConfig.from_json({"epochs": 2}) == TrainConfig(epochs=2)
    with pytest.raises(ParamError, match=r"^epochs must be >= 1, got 0$"):
        TrainConfig.from_json({"epochs": 0})
    # record=False fields are not in to_json: they take their default, or what the caller sets
    p = StudiesParams(workers=3, threads=2)
    assert "workers" not in p.to_json()
    assert StudiesParams.from_json(p.to_json()).workers is None
    assert StudiesParams.from_json(p.to_json(), workers=3, threads=2) == p
    # a key that is no parameter is refused by name, or left out on request
    with pytest.raises(ParamError, match=r"^time_offset_source is not a parameter of TrainConfig$"):
        TrainConfig.from_json({"epochs": 2, "time_offset_source": "clock"})
    kept = TrainConfig.from_json({"epochs": 2, "time_offset_source": "clock"}, unknown="ignore")
    assert kept == TrainConfig(epochs=2)
    with pytest.raises(ParamError, match="must be given as a JSON object, got list"):
        TrainConfig.from_json([1, 2])
