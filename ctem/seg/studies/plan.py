"""The studies' plan of runs (:func:`plan_runs`): the shared plan (:func:`ctem.seg.benchmark_plan.plan_runs`)
around DABNet-Lite's headline run, with Table V's models in the paper's row order and the budget shared."""

from __future__ import annotations

from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.benchmark_plan import plan_runs as _plan
from ctem.seg.studies.paper import PAPER_TABLE_V
from ctem.seg.studies.params import HEADLINE, StudiesParams


def table5_models(params: StudiesParams) -> list[str]:
    """The models of Table V: ``params.models`` or every registered one, DABNet-Lite included, in the paper's
    row order (models the paper lacks last, in registry order)."""
    from ctem.seg.models import check_names, names  # torch: the command line reads this module for --help

    models = list(params.models) if params.models else names()
    check_names(models + ([params.peer] if params.peer else []))
    if HEADLINE not in models:
        models.append(HEADLINE)
    order = list(PAPER_TABLE_V)
    return sorted(dict.fromkeys(models), key=lambda m: (order.index(m) if m in order else len(order),
                                                        models.index(m)))


def plan_runs(params: StudiesParams) -> list[RunPlan]:
    """Every run of the set with its time limit and seed (:func:`ctem.seg.benchmark_plan.plan_runs`): the long
    headline run, DABNet-Lite's runs at every seed, Fig. 11's shares at every seed, the best peer at every seed,
    the other peers and Table IV's grid, every run but the headline at the same limit."""
    models = table5_models(params)
    repeated = (params.peer,) if params.peer in models else ()
    return _plan(params.studies, batch_size=params.batch_size, models=models, ratio_models=(HEADLINE,),
                 ratios=params.ratios, headline=HEADLINE, budget_s=params.budget_s(),
                 headline_share=params.headline_share, seeds=params.seeds, repeated=repeated)


__all__ = ["RunPlan", "plan_runs", "table5_models"]
