"""The paper's segmentation studies at a stated budget, resumable run by run, and ``docs/results.md`` from them.

One set of runs covers

* **Table V**: every registered model (or ``models``) trained with the same recipe on the train split, batch 8;
* **Table IV**: DABNet's (M, N) grid (:data:`ctem.seg.config.BLOCKS_GRID`); its (2, 2) batch-8 row *is*
  DABNet-Lite's first-seed Table V run;
* **Fig. 11**: DABNet-Lite trained on a fixed set of train images of which 0-100 % (``ratios``) use their full
  label and the rest their partial mask (:func:`ctem.seg.benchmark.partial_ratio_selection`).

**Budget.** ``budget_minutes`` of training wall time for the whole set (default 180 on CPU): one long DABNet-Lite
run, the headline, may use ``headline_share`` of it (a third: 60 of 180 minutes); every other run has the same
limit, an equal share of the rest. DABNet-Lite, the best peer (``peer``) and every Fig. 11 share run once per seed
(``seeds``); a row of the tables is the mean of its seeds with the lowest and highest
(:mod:`ctem.seg.studies.spread`). A run is one training call (:func:`ctem.seg.train.train` with its limit as
``TrainConfig.time_limit_s``) that stops before an epoch that, at its mean pace so far, would end past its limit,
or at ``max_epochs``; it always trains at least one epoch (so a run whose single epoch is longer than its limit
overshoots it: the doc shows limit and use side by side). The validation after each epoch is inside the budget;
evaluation on the test split, profiling and the colour baseline are outside it (their time is recorded too). On
CUDA the default is the paper's budget: no time limit, ``max_epochs`` epochs per run at the images' own size (the
paper gives no epoch count: 100, at which the learning rate has decayed to 0.96^100 = 1.7 % of its start, is
ours).

**Store.** Each finished run is one JSON file ``RESULTS/runs/<run>.json`` (schema ``studies_run``: test mIoU,
per-class IoU and recall, confusion, complexity and speed, the colour classifier's scores on the same training
set, the epoch history, the budget, date and commit) and is skipped by a later invocation whose plan gives it
the same ``spec``; a record made under another spec (budget, size, dataset, ...) is replaced only with
``overwrite``. Training folders (checkpoints) live in ``WORK/<run>/`` with a ``progress.json`` (schema
``studies_progress``: what the checkpoint trains, written before training starts): an interrupted run resumes from
its last finished epoch. The invocation itself is ``RESULTS/studies.json`` (schema ``studies``: command, parameters,
plan, dataset, date, commit), from which with the records alone :func:`draw_pictures` draws the pictures again
and the command line renders ``docs/results.md`` (:mod:`ctem.cli.studies_page`).

The runs are those of the plan and the runner that ``benchmark-models`` uses too
(:func:`ctem.seg.benchmark_plan.plan_runs`, :class:`ctem.seg.benchmark_runner.Runner`): ``benchmark-models`` is
the case of one study without a budget, seeds or a headline run. The library logs one line per run (its module
logger); the command is ``ctem studies``.

Where each part lives: :mod:`~ctem.seg.studies.params` (the parameters, the headline model, the CPU defaults),
:mod:`.plan` (the runs and their time limits), :mod:`.run` (running them: training within the limit, resumable,
evaluation, profiling, the colour classifier, the report), :mod:`.store` (the run records and their provenance),
:mod:`.paper` (the paper's figures), :mod:`.fit` (the saturating fit of a learning curve), :mod:`.goals` (the
reproduction's goals and verdicts), :mod:`.spread` (rows of seeds: mean and spread), :mod:`.pictures` (the
pictures, and the kept JSON read back), :mod:`.text`
(how numbers are written).
"""

from ctem.seg.studies.fit import SaturatingFit, saturating_fit
from ctem.seg.studies.goals import (
    GOAL_CLASS_IOU,
    GOAL_COLOUR_MIOU,
    GOAL_FLAT_FRACTION,
    GOAL_FLAT_POINTS,
    GOAL_MIOU,
    GOAL_PARTIAL_GAP,
    goals,
)
from ctem.seg.studies.paper import (
    PAPER_FIG11_SKETCH,
    PAPER_FIG11_TEXT,
    PAPER_FULL_MIOU,
    PAPER_RECALL,
    PAPER_TABLE_IV,
    PAPER_TABLE_V,
)
from ctem.seg.studies.params import CPU_BUDGET_MINUTES, CPU_SIZE, HEADLINE, TABLES, StudiesParams, full_budget_hint
from ctem.seg.studies.pictures import StudiesResults, draw_pictures, load_results
from ctem.seg.studies.plan import RunPlan, plan_runs, table5_models
from ctem.seg.studies.run import StudiesReport, run_studies
from ctem.seg.studies.spread import Spread, compare, compare_text, headline_record, rows, spread
from ctem.seg.studies.store import dataset_fingerprint, git_commit, read_records, record_path
from ctem.seg.studies.text import minutes, pct

__all__ = [
    "CPU_BUDGET_MINUTES",
    "CPU_SIZE",
    "GOAL_CLASS_IOU",
    "GOAL_COLOUR_MIOU",
    "GOAL_FLAT_FRACTION",
    "GOAL_FLAT_POINTS",
    "GOAL_MIOU",
    "GOAL_PARTIAL_GAP",
    "HEADLINE",
    "PAPER_FIG11_SKETCH",
    "PAPER_FIG11_TEXT",
    "PAPER_FULL_MIOU",
    "PAPER_RECALL",
    "PAPER_TABLE_IV",
    "PAPER_TABLE_V",
    "TABLES",
    "RunPlan",
    "SaturatingFit",
    "StudiesParams",
    "StudiesReport",
    "Spread",
    "StudiesResults",
    "compare",
    "compare_text",
    "dataset_fingerprint",
    "draw_pictures",
    "full_budget_hint",
    "git_commit",
    "goals",
    "headline_record",
    "load_results",
    "minutes",
    "pct",
    "plan_runs",
    "read_records",
    "record_path",
    "rows",
    "run_studies",
    "saturating_fit",
    "spread",
    "table5_models",
]
