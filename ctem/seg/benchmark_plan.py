"""The plan of runs that ``benchmark-models`` and the studies share (:func:`plan_runs`): which networks are trained
on which training set, the tables each run serves and its time limit.

A run is one :class:`RunPlan`: one model (one setting of DABNet's (M, N) grid, one fully labelled share of
Fig. 11) trained, evaluated on the test split and profiled by :class:`ctem.seg.benchmark_runner.Runner`.
``benchmark-models`` plans one study without a budget (``table5``: the models given; ``table4``: the grid;
``fig11``: each model on each share); the studies (:mod:`ctem.seg.studies`) plan all three around a *headline run*,
give every compared run the same budget and repeat the runs a comparison rests on with several seeds.
"""

from __future__ import annotations

import math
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
    #: the run's seed (weights, shuffling, augmentation, Fig. 11's selection); None: the settings'
    seed: int | None = None
    group: str | None = None  #: the runs that differ only by seed share a group (a table row); None: the name

    @property
    def row(self) -> str:
        """The table row the run belongs to: its group, else its name."""
        return self.group or self.name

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
                "headline": self.headline, "time_limit_s": self.time_limit_s, "seed": self.seed, "group": self.group}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RunPlan:
        """The plan that :meth:`to_json` wrote (``studies.json``; one written before seeds and groups has neither)."""
        options = tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in d["options"].items()))
        return cls(name=d["name"], model=d["model"], options=options, batch_size=d["batch_size"],
                   tables=tuple(d["tables"]), ratio=d["ratio"], headline=d["headline"],
                   time_limit_s=d["time_limit_s"], seed=d.get("seed"), group=d.get("group"))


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


def _ms(seconds: float) -> float:
    """``seconds`` rounded down to the millisecond: the limits never add up to more than the budget."""
    return math.floor(seconds * 1000) / 1000


def seeded(name: str, seed: int, seeds: Sequence[int]) -> str:
    """A repeated run's name: ``name`` for the first of ``seeds``, ``name-s<seed>`` for the others."""
    return name if seed == seeds[0] else f"{name}-s{seed}"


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
    seeds: Sequence[int] | None = None,
    repeated: Sequence[str] = (),
) -> list[RunPlan]:
    """Every run of ``tables`` (``table5``, ``table4``, ``fig11``).

    Without ``seeds`` (``benchmark-models``): one run per row, no seed of its own: each of ``models`` (Table V),
    each of ``ratio_models`` at each of ``ratios`` (Fig. 11), DABNet's grid (Table IV); with ``headline``, that
    model's run comes first, is the headline and is Table IV's (2, 2) row when the batch is 8.

    With ``seeds`` (the studies): the ``headline`` model's Table V run, each of ``repeated`` and every Fig. 11 run is
    trained once per seed (a group of runs, one table row: mean and spread); the other runs once, with the first
    seed. Every one of those runs has the same time limit: an equal race. With a ``budget_s`` and a
    ``headline_share`` above 0, one more run of the headline model, ``<headline>-long``, may use that share of the
    budget; it is the headline (the document's per-class table, learning curve and pictures) and has a marked row
    of its own in Table V; the equal runs share the rest. Without a budget every run trains the same epochs and the
    headline model's first-seed run is the headline.

    Order: the headline, the headline model's runs, Fig. 11's, the repeated peers', the other models', Table IV's:
    the runs the goals are judged on come first (an interrupted set has them)."""
    tables = set(tables)
    one = seeds is None
    seeds = tuple(seeds) if seeds is not None else (None,)  # type: ignore[assignment]
    first = seeds[0]
    head_tables = ("table5", "table4") if batch_size == 8 and "table4" in tables else ("table5",)
    long_run = not one and headline is not None and budget_s is not None and headline_share > 0
    equal: list[dict[str, Any]] = []

    def add(name: str, model: str, tabs: tuple[str, ...], *, options: tuple = (), batch: int = batch_size,
            ratio: float | None = None, runs_seeds: Sequence[Any] = (first,), head: bool = False) -> None:
        for s in runs_seeds:
            equal.append(dict(name=name if one else seeded(name, s, seeds), model=model, options=options,
                              batch_size=batch, tables=tabs if s == first else tuple(t for t in tabs if t != "table4"),
                              ratio=ratio, headline=head and s == first and not long_run, seed=s,
                              group=None if one or len(runs_seeds) == 1 else name))

    if headline is not None:
        add(headline, headline, head_tables, runs_seeds=seeds, head=True)
    if "fig11" in tables:
        for m in ratio_models:
            for r in ratios:
                add(run_name(m, ratio=float(r)), m, ("fig11",), ratio=float(r), runs_seeds=seeds)
    if "table5" in tables:
        rest = [m for m in models if m != headline]
        for m in sorted(rest, key=lambda m: m not in repeated):
            add(run_name(m), m, ("table5",), runs_seeds=seeds if m in repeated else (first,))
    if "table4" in tables:
        for m, n, b in BLOCKS_GRID:
            if headline is not None and (m, n, b) == (2, 2, batch_size):
                continue  # the headline model's run
            add(run_name("dabnet", {"modules": (m, n)}, b), "dabnet", ("table4",), options=(("modules", (m, n)),),
                batch=b)
    plans = []
    share = headline_share if long_run else 0.0
    if long_run:
        plans.append(RunPlan(name=f"{headline}-long", model=headline, options=(), batch_size=batch_size,
                             tables=("table5",), headline=True, time_limit_s=_ms(budget_s * share), seed=first))
    for r in equal:
        limit = None if budget_s is None else _ms(budget_s * (1 - share) / len(equal))
        plans.append(RunPlan(time_limit_s=limit, **r))
    return plans


__all__ = ["STUDY_TABLES", "RunPlan", "jsonable_options", "plan_runs", "run_name", "seeded"]
