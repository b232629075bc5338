"""The plan of runs that ``benchmark-models`` and the studies share (:func:`plan_runs`): which networks are trained
on which training set, the tables each run serves and its time limit.

A run is one :class:`RunPlan`: one model (one setting of DABNet's (M, N) grid, one fully labelled share of
Fig. 11) trained, evaluated on the test split and profiled by :class:`ctem.seg.benchmark_runner.Runner`.
``benchmark-models`` plans one study without a budget (``table5``: the models given; ``table4``: the grid;
``fig11``: each model on each share); the studies (:mod:`ctem.seg.studies`) plan all three around a *headline run*
that serves Table V and Table IV at once and share a budget among the runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ctem.seg.config import BLOCKS_GRID

#: what each benchmark-models study plans
STUDY_TABLES = {"none": "table5", "blocks": "table4", "partial-ratio": "fig11"}


@dataclass(frozen=True)
class RunPlan:
    """One run: what it trains, which tables it serves and its time limit."""

    name: str
    model: str
    options: tuple[tuple[str, Any], ...]  #: builder options, sorted items (``modules`` as a tuple)
    batch_size: int
    tables: tuple[str, ...]
    ratio: float | None = None  #: Fig. 11's fully labelled share (%), None: the train split
    headline: bool = False
    time_limit_s: float | None = None

    @property
    def options_dict(self) -> dict[str, Any]:
        return dict(self.options)

    @property
    def modules(self) -> tuple[int, int] | None:
        """DABNet's (M, N) (DABNet-Lite's is (2, 2)), None for other models."""
        if "modules" in self.options_dict:
            return tuple(self.options_dict["modules"])  # type: ignore[return-value]
        return {"dabnet": (3, 6), "dabnet-lite": (2, 2)}.get(self.model)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "model": self.model, "options": jsonable_options(self.options_dict),
                "batch_size": self.batch_size, "tables": list(self.tables), "ratio": self.ratio,
                "headline": self.headline, "time_limit_s": self.time_limit_s}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RunPlan:
        """The plan that :meth:`to_json` wrote (``studies.json``)."""
        options = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in d["options"].items()))
        return cls(name=d["name"], model=d["model"], options=options, batch_size=d["batch_size"],
                   tables=tuple(d["tables"]), ratio=d["ratio"], headline=d["headline"],
                   time_limit_s=d["time_limit_s"])


def jsonable_options(options: dict[str, Any]) -> dict[str, Any]:
    """Builder options as JSON writes them (tuples as lists)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()}


def run_name(model: str, options: dict[str, Any] | None = None, batch: int | None = None,
             ratio: float | None = None) -> str:
    """A run's name: the model, then DABNet's ``-m<M>n<N>``, ``-b<batch>`` and ``-full<share>`` where given."""
    name = model
    if options and "modules" in options:
        m, n = options["modules"]
        name += f"-m{m}n{n}"
    if batch is not None:
        name += f"-b{batch}"
    if ratio is not None:
        name += f"-full{ratio:g}"
    return name


def plan_runs(
    tables: Sequence[str],
    *,
    batch_size: int,
    models: Sequence[str] = (),
    ratio_models: Sequence[str] = (),
    ratios: Sequence[float] = (),
    headline: str | None = None,
    budget_s: float | None = None,
    headline_share: float = 1 / 3,
) -> list[RunPlan]:
    """Every run of ``tables`` (``table5``, ``table4``, ``fig11``), in this order: the ``headline`` run (a model
    trained on the train split at ``batch_size``; it serves Table V, and Table IV as its (2, 2) row when the batch
    is 8), each of ``ratio_models`` at each of ``ratios`` (Fig. 11), the other ``models`` (Table V), then DABNet's
    grid (Table IV, without the headline's row). Without a budget no run has a time limit; with one, the headline
    run may use ``headline_share`` of it (all of it when alone) and the others share the rest equally."""
    tables = set(tables)
    runs: list[dict[str, Any]] = []
    if headline is not None:
        head_tables = ("table5", "table4") if batch_size == 8 and "table4" in tables else ("table5",)
        runs.append(dict(name=headline, model=headline, options=(), batch_size=batch_size, tables=head_tables,
                         headline=True))
    if "fig11" in tables:
        for m in ratio_models:
            for r in ratios:
                runs.append(dict(name=run_name(m, ratio=float(r)), model=m, options=(), batch_size=batch_size,
                                 tables=("fig11",), ratio=float(r)))
    if "table5" in tables:
        for m in models:
            if m != headline:
                runs.append(dict(name=run_name(m), model=m, options=(), batch_size=batch_size, tables=("table5",)))
    if "table4" in tables:
        for m, n, b in BLOCKS_GRID:
            if headline is not None and (m, n, b) == (2, 2, batch_size):
                continue  # the headline run
            runs.append(dict(name=run_name("dabnet", {"modules": (m, n)}, b), model="dabnet",
                             options=(("modules", (m, n)),), batch_size=b, tables=("table4",)))
    others = max(1, len(runs) - 1)
    plans = []
    for i, r in enumerate(runs):
        limit = None
        if budget_s is not None:
            limit = budget_s * headline_share if i == 0 and len(runs) > 1 else \
                budget_s if i == 0 else budget_s * (1 - headline_share) / others
            limit = round(limit, 3)
        plans.append(RunPlan(time_limit_s=limit, **r))
    return plans


__all__ = ["STUDY_TABLES", "RunPlan", "jsonable_options", "plan_runs", "run_name"]
