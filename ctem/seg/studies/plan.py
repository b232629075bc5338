"""The plan of a set of runs: which runs, the tables each serves and its share of the budget (:func:`plan_runs`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ctem.seg.config import BLOCKS_GRID
from ctem.seg.studies.paper import PAPER_TABLE_V
from ctem.seg.studies.params import HEADLINE, StudiesParams


@dataclass(frozen=True)
class RunPlan:
    """One run of the set: what it trains, which tables it serves and its time limit."""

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
        return {"name": self.name, "model": self.model, "options": _jsonable_options(self.options_dict),
                "batch_size": self.batch_size, "tables": list(self.tables), "ratio": self.ratio,
                "headline": self.headline, "time_limit_s": self.time_limit_s}


def _jsonable_options(options: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()}


def table5_models(params: StudiesParams) -> list[str]:
    """The models of Table V: ``params.models`` or every registered one, DABNet-Lite included, in the paper's
    row order (models the paper lacks last, in registry order)."""
    from ctem.seg.models import check_names, names

    models = list(params.models) if params.models else names()
    check_names(models)
    if HEADLINE not in models:
        models.append(HEADLINE)
    order = list(PAPER_TABLE_V)
    return sorted(dict.fromkeys(models), key=lambda m: (order.index(m) if m in order else len(order),
                                                        models.index(m)))


def plan_runs(params: StudiesParams) -> list[RunPlan]:
    """Every run of the set with its time limit: the headline run first, then Fig. 11's ratios, Table V's peers
    and Table IV's grid. The runs that the goals are judged on come first (an interrupted set has them), and a
    run's limit does not depend on its place."""
    from ctem.seg.benchmark import _run_name

    studies = set(params.studies)
    head_tables = ("table5", "table4") if params.batch_size == 8 and "table4" in studies else ("table5",)
    runs: list[dict[str, Any]] = [dict(name=HEADLINE, model=HEADLINE, options=(), batch_size=params.batch_size,
                                       tables=head_tables, headline=True)]
    if "fig11" in studies:
        for r in params.ratios:
            runs.append(dict(name=_run_name(HEADLINE, {}, ratio=float(r)), model=HEADLINE, options=(),
                             batch_size=params.batch_size, tables=("fig11",), ratio=float(r)))
    models = table5_models(params)
    if "table5" in studies:
        for m in models:
            if m != HEADLINE:
                runs.append(dict(name=_run_name(m, {}), model=m, options=(), batch_size=params.batch_size,
                                 tables=("table5",)))
    if "table4" in studies:
        for m, n, b in BLOCKS_GRID:
            if (m, n, b) == (2, 2, params.batch_size):
                continue  # the headline run
            runs.append(dict(name=_run_name("dabnet", {"modules": (m, n)}, b), model="dabnet",
                             options=(("modules", (m, n)),), batch_size=b, tables=("table4",)))
    budget = params.budget_s()
    others = max(1, len(runs) - 1)
    plans = []
    for i, r in enumerate(runs):
        limit = None
        if budget is not None:
            limit = budget * params.headline_share if i == 0 and len(runs) > 1 else \
                budget if i == 0 else budget * (1 - params.headline_share) / others
            limit = round(limit, 3)
        plans.append(RunPlan(time_limit_s=limit, **r))
    return plans
