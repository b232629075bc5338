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
    return _plan(params.studies, batch_size=params.batch_size, models=table5_models(params),
                 ratio_models=(HEADLINE,), ratios=params.ratios, headline=HEADLINE, budget_s=params.budget_s(),
                 headline_share=params.headline_share)


__all__ = ["RunPlan", "plan_runs", "table5_models"]
