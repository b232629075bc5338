"""The paper's segmentation studies at a stated budget: Table V, Table IV and Fig. 11 in one command, written to
``docs/results.md`` with its pictures under ``docs/results/`` (see :mod:`ctem.seg.studies`).

    python tools/run_studies.py DATASET [--budget-minutes 180] [--size 135x240] [--device cpu|cuda]
    python tools/run_studies.py --report-only          # the Markdown and pictures again, from the kept JSON

DABNet-Lite's headline run may use a third of the budget, the other runs share the rest; each run stops before
an epoch that would end past its limit. Finished runs are kept as ``docs/results/runs/<run>.json`` and skipped by
the next invocation (an interrupted one loses at most the run in progress, which resumes from its checkpoint in
``--work``). With ``--device cuda`` and no ``--budget-minutes`` every run trains ``--max-epochs`` (100) at the
images' own size.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ctem.errors import CtemError
from ctem.stage import ParamError


def _hxw(text: str, name: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CtemError(f"--{name} must be HxW (e.g. 135x240), got {text!r}") from None
    return h, w


def _list(text: str | None, cast, name: str) -> tuple | None:
    if text is None:
        return None
    if text.strip().lower() in ("", "none"):
        return ()
    try:
        return tuple(cast(v.strip()) for v in text.split(",") if v.strip())
    except ValueError:
        raise CtemError(f"--{name} must be a comma-separated list, got {text!r}") from None


def parser():
    from ctem.seg.studies import StudiesParams as P

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, nargs="?", help="Dataset folder (build-splits layout); not needed with "
                                                           "--report-only.")
    ap.add_argument("--results", type=Path, default=Path("docs/results"),
                    help="Folder of the run records (runs/*.json), studies.json and the pictures.")
    ap.add_argument("--doc", type=Path, default=None, help="The Markdown to write (default: RESULTS.md, i.e. "
                                                            "docs/results.md).")
    ap.add_argument("--work", type=Path, default=None, help="Training folders with the checkpoints (default: "
                                                            "~/.cache/ctem/studies/<dataset fingerprint>).")
    ap.add_argument("--report-only", action="store_true", help="Only regenerate the Markdown and pictures from the "
                                                               "kept JSON.")
    ap.add_argument("--overwrite", action="store_true", help="Run again the runs recorded under another plan "
                                                             "(budget, size, dataset) and replace their records.")
    ap.add_argument("--budget-minutes", type=float, default=None, help=P.doc("budget_minutes"))
    ap.add_argument("--headline-share", type=float, default=P.default("headline_share"),
                    help=P.doc("headline_share") + " [default: 1/3]")
    ap.add_argument("--max-epochs", type=int, default=P.default("max_epochs"), help=P.doc("max_epochs"))
    ap.add_argument("--size", default=None, help=P.doc("size"))
    ap.add_argument("--device", default=P.default("device"), help=P.doc("device"))
    ap.add_argument("--models", default=None, help="Comma-separated. " + P.doc("models"))
    ap.add_argument("--studies", default=None, help="Comma-separated. " + P.doc("studies")
                    + " [default: table5,table4,fig11]")
    ap.add_argument("--ratios", default=None, help="Comma-separated. " + P.doc("ratios")
                    + f" [default: {','.join(f'{r:g}' for r in P.default('ratios'))}]")
    ap.add_argument("--ratio-images", type=int, default=P.default("ratio_images"), help=P.doc("ratio_images"))
    ap.add_argument("--batch-size", type=int, default=P.default("batch_size"), help=P.doc("batch_size"))
    ap.add_argument("--seed", type=int, default=P.default("seed"), help=P.doc("seed"))
    ap.add_argument("--no-augment", action="store_true", help="Train without augmentation.")
    ap.add_argument("--profile-size", default="540x960", help=P.doc("profile_size"))
    ap.add_argument("--profile-threads", type=int, default=P.default("profile_threads"), help=P.doc("profile_threads"))
    ap.add_argument("--fps-warmup", type=int, default=P.default("fps_warmup"), help=P.doc("fps_warmup"))
    ap.add_argument("--fps-repeats", type=int, default=P.default("fps_repeats"), help=P.doc("fps_repeats"))
    ap.add_argument("--overlays", type=int, default=P.default("overlays"), help=P.doc("overlays"))
    ap.add_argument("--workers", type=int, default=None, help=P.doc("workers"))
    ap.add_argument("--threads", type=int, default=None, help=P.doc("threads"))
    ap.add_argument("--in-process-profile", action="store_true", help="Profile in this process (faster, noisier).")
    ap.add_argument("-q", "--quiet", action="store_true", help="No progress and no messages but errors.")
    for action in ap._actions:  # the parameters' docs say "100 %": argparse would read it as a format
        if action.help:
            action.help = action.help.replace("%", "%%")
    return ap


def params_from(args):
    from ctem.seg.studies import StudiesParams

    ratios = _list(args.ratios, float, "ratios")
    return StudiesParams(
        budget_minutes=args.budget_minutes, headline_share=args.headline_share, max_epochs=args.max_epochs,
        size=_hxw(args.size, "size") if args.size else None, device=args.device,
        models=_list(args.models, str, "models") or None,
        studies=_list(args.studies, str, "studies") if args.studies is not None else StudiesParams.default("studies"),
        ratios=ratios if ratios is not None else StudiesParams.default("ratios"), ratio_images=args.ratio_images,
        batch_size=args.batch_size, seed=args.seed, augment=not args.no_augment,
        profile_size=_hxw(args.profile_size, "profile-size"), profile_threads=args.profile_threads,
        fps_warmup=args.fps_warmup, fps_repeats=args.fps_repeats, overlays=args.overlays, workers=args.workers,
        threads=args.threads, fresh_process=not args.in_process_profile)


def show(report, doc: Path) -> None:
    """The goals table and where the document went."""
    from rich.table import Table

    from ctem.console import console, is_quiet
    from ctem.seg.studies import goals

    if is_quiet():
        return
    by_name = {r["name"]: r for r in report.records}
    table = Table(title=f"goals ({len(report.ran)} run(s) trained now, {len(report.skipped)} kept from before)")
    for col in ("goal", "target", "measured", "verdict"):
        table.add_column(col)
    for g in goals(by_name, report.dataset["classes"]):
        table.add_row(g["goal"], g["target"], g["measured"], g["verdict"])
    console.print(table)
    console.print(f"wrote {doc}")


def main(argv: list[str] | None = None) -> int:
    from ctem.cli.options import flag
    from ctem.console import error, set_quiet

    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    set_quiet(args.quiet)
    try:
        from ctem.seg.studies import run_studies, write_results

        doc = args.doc if args.doc is not None else args.results.with_suffix(".md")
        if args.report_only:
            write_results(args.results, doc)
            if not args.quiet:
                print(f"wrote {doc}", file=sys.stderr)
            return 0
        if args.dataset is None:
            raise CtemError("DATASET is needed (or --report-only)")
        report = run_studies(args.dataset, args.results, params=params_from(args), work=args.work, doc=doc,
                             command=shlex.join(["python", "tools/run_studies.py", *argv]), overwrite=args.overwrite)
        show(report, doc)
    except ParamError as e:
        error(e.render(flag(e.param)))
        return 1
    except CtemError as e:
        error(str(e))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
