"""``ctem demo``: a small synthetic yard through every stage of ctem, with pictures and a summary.

The whole demo folder is written atomically: it appears complete, or not at all. :func:`run_demo` returns a
:class:`DemoReport` (every stage with its time, where it wrote and the stage's own report) and hands each stage
to ``on_stage`` as it finishes, so that the command line can render it at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import info
from ctem.io.atomic import atomic_dir
from ctem.io.labels import read_label
from ctem.io.layout import Collection, frame_name
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.seg.plots import plot_learning_curve
from ctem.stage import Params, param

DEMO_PARTIAL_TRIAL = "trial_003"  #: the partially labelled trial (train only); the others give train, val, test
DEMO_CALIBRATED_TRIAL = "trial_000"  #: the trial whose extrinsic and clock offset ``ctem calibrate`` estimates
TRAIN_SIZE = (135, 240)  #: (H, W) the toy training's images are resized to, whatever the yard's size


@dataclass(frozen=True)
class DemoParams(Params):
    """How big the demo's yard and its toy training are. The defaults are ``ctem demo``'s (a few minutes on 2
    cores); a smaller demo runs the same stages on less (the test suite's, say)."""

    trials: int = param(4, "Trials of the synthetic yard: one per split, plus the partially labelled one.", ge=4)
    frames: int = param(60, "Frames per trial: the property fit and the route scoring need the rover to drive "
                            "onto ground it saw a few seconds before (40 frames are too few).", ge=60)
    height: int = param(270, "Image height of the yard's camera in pixels.", ge=90)
    width: int = param(480, "Image width of the yard's camera in pixels.", ge=160)
    epochs: int = param(6, "Epochs of the toy training (DABNet-Lite at 135x240, whatever the yard's size).", ge=1)
    seed: int = param(0, "Random seed of the synthetic yard, the partial labels and the splits.", ge=0)


@dataclass
class DemoStage:
    """One finished stage of the demo."""

    #: which stage: synth, calibrate, propagate, review, partial, splits, benchmark, properties, map, report, picture
    key: str
    name: str  #: what it did, in words
    seconds: float
    where: Path  #: its output (in the final demo folder)
    result: Any = None  #: the stage's own report (SplitsReport, BenchmarkReport, ...), None for pictures


@dataclass
class DemoReport:
    out: Path
    stages: list[DemoStage] = field(default_factory=list)
    #: the command (and its time) that gives the figures of docs/results.md, where the toy budget gives a glimpse
    results_command: str = ""

    @property
    def page(self) -> Path:
        """The HTML report of everything (``ctem report``)."""
        return self.out / "report" / "index.html"

    @property
    def learning_curve(self) -> Path:
        """The toy training's loss and validation mIoU per epoch (``learning_curve.png``)."""
        return self.out / LEARNING_CURVE


LEARNING_CURVE = "learning_curve.png"


def learning_curve_picture(train_json: Path, out_png: Path, title: str) -> Path:
    """The loss and validation mIoU per epoch of a training run (its ``train.json``) as a picture."""
    plot_learning_curve(read_json(train_json, "train")["history"], out_png, title)
    return out_png


def overview_picture(collection: Path, out_png: Path, frames_per_trial: int = 3, trials: int = 2) -> Path:
    """Colour, depth and label overlay for a few frames of the first trials (one row per frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    coll = Collection.open(collection)
    classes = coll.classes
    rows = []
    for t in coll.trials()[:trials]:
        with Recording(t.recording_path) as rec:
            for i in np.linspace(0, rec.num_frames - 1, frames_per_trial).astype(int):
                label = read_label(t.frame_path("ground_truth", int(i)), classes=classes)
                rows.append((f"{t.id} {frame_name(int(i))}", rec.color(int(i)), rec.depth(int(i)), label))
    fig, axes = plt.subplots(len(rows), 3, figsize=(12, 2.4 * len(rows)), squeeze=False)
    for r, (title, color, depth, label) in enumerate(rows):
        overlay = (0.5 * color + 0.5 * classes.colorize(label)).astype(np.uint8)
        shown = np.where(depth > 0, depth, np.nan)
        axes[r, 0].imshow(color)
        im = axes[r, 1].imshow(shown, cmap="viridis")
        fig.colorbar(im, ax=axes[r, 1], fraction=0.03, label="depth (m)")
        axes[r, 2].imshow(overlay)
        axes[r, 0].set_ylabel(title, fontsize=8)
        for c, name in enumerate(("colour", "depth (holes white)", "ground truth overlay")):
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(name)
    handles = [matplotlib.patches.Patch(color=np.asarray(c.color) / 255.0, label=c.name) for c in classes.classes]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles))
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def run_demo(out: Path | str = "ctem-demo", *, params: DemoParams | None = None, overwrite: bool = False,
             on_stage: Callable[[DemoStage], None] | None = None) -> DemoReport:
    """Run every stage on a small synthetic yard (``params``, default :class:`DemoParams`) into ``out``; returns
    where everything went and what each stage reported (``on_stage`` gets each stage as it finishes)."""
    # the stages import torch and Open3D: imported when the demo runs, not when the command line lists it
    from ctem.labels.partial import (
        PartialParams,
        make_partial_collection,
        partial_figure_from_collection,
        pick_figure_frames,
    )
    from ctem.labels.propagation import PropagationParams, propagate_collection, save_propagation_overlay
    from ctem.properties.demo import demo_properties
    from ctem.seg.benchmark import run_demo_benchmark
    from ctem.seg.studies import full_budget_hint
    from ctem.splits import SplitParams, build_splits
    from ctem.synth.generate import SynthParams, synth_collection

    p = params or DemoParams()
    seed = p.seed  # of every random stage
    th, tw = TRAIN_SIZE
    out = Path(out)
    report = DemoReport(out, results_command=full_budget_hint())

    def _stage(name: str, where: str, fn: Callable[[], object], key: str = "picture") -> None:
        """Run one stage; ``where`` is its output, relative to the demo folder."""
        info(f"demo: {name}", style="bold cyan")
        t0 = time.perf_counter()
        result = fn()
        stage = DemoStage(key, name, time.perf_counter() - t0, report.out / where, result)
        report.stages.append(stage)
        if on_stage is not None:
            on_stage(stage)

    with atomic_dir(out, overwrite) as tmp:
        col = tmp / "collection"
        h, w = p.height, p.width
        _stage(f"synth: {p.trials} trials x {p.frames} frames at {w}x{h}", "collection",
               lambda: synth_collection(col, params=SynthParams(p.trials, p.frames, h, w, seed)), "synth")
        _stage("overview picture (colour, depth, labels)", "overview.png",
               lambda: overview_picture(col, tmp / "overview.png"))

        def calibrate_stage():  # the realistic sensor's planted extrinsic bias, estimated and stored
            from ctem.labels.calibrate import run_calibrate  # as the stages above: when the demo runs

            return run_calibrate(col, trials=[DEMO_CALIBRATED_TRIAL], store=True)

        _stage(f"calibrate {DEMO_CALIBRATED_TRIAL}: camera-to-body extrinsic and clock offset from the recording, "
               "stored", f"collection/trials/{DEMO_CALIBRATED_TRIAL}/calibrate.json", calibrate_stage, "calibrate")
        _stage("propagate-labels from the key frames (every 10th)", "collection/trials/*/labels",
               lambda: propagate_collection(col, params=PropagationParams(workers=2)), "propagate")

        def review_round_stage():  # the annotation loop, once, with the ground truth as the annotator
            from ctem.labels.review import review_round  # as the stages above: when the demo runs

            return review_round(col, tmp / "review", top=2)

        _stage("review round: export the review queue, correct it from ground truth, propagate again",
               "review", review_round_stage, "review")
        _stage("propagation overlay picture", "propagation.png",
               lambda: save_propagation_overlay(col, "trial_000", out_png=tmp / "propagation.png"))
        _stage("make-partial from the propagated labels", "collection/trials/*/partial",
               lambda: make_partial_collection(col, params=PartialParams(source="labels", per_class=True, seed=seed)),
               "partial")

        def partial_picture():
            frames = pick_figure_frames(col, DEMO_PARTIAL_TRIAL, 3)
            with Recording(Collection.open(col).trial(DEMO_PARTIAL_TRIAL).recording_path) as rec:
                images = {i: rec.color(i) for i in frames}
            partial_figure_from_collection(col, DEMO_PARTIAL_TRIAL, images, tmp / "partial.png")

        _stage("partial-label picture (like the paper's Fig. 7)", "partial.png", partial_picture)
        _stage(f"build-splits by trial ({DEMO_PARTIAL_TRIAL} partially labelled, train only)", "dataset",
               lambda: build_splits(col, tmp / "dataset",
                                    params=SplitParams(partial_trials=(DEMO_PARTIAL_TRIAL,), seed=seed)), "splits")
        _stage(f"benchmark-models (toy budget: DABNet-Lite, {th}x{tw}, {p.epochs} epochs)", "benchmark",
               lambda: run_demo_benchmark(tmp / "dataset", tmp / "benchmark", models=("dabnet-lite",), epochs=p.epochs,
                                          size=TRAIN_SIZE, seed=seed, validate=True), "benchmark")
        _stage("learning-curve picture (the toy training's loss and validation mIoU per epoch)", LEARNING_CURVE,
               lambda: learning_curve_picture(tmp / "benchmark" / "runs" / "dabnet-lite" / "train.json",
                                              tmp / LEARNING_CURVE,
                                              f"DABNet-Lite, toy budget: {p.epochs} epochs at {th}x{tw}"))
        _stage("terrain properties: fit per class, dense maps, routes", "properties",
               lambda: demo_properties(col, tmp / "benchmark" / "runs" / "dabnet-lite" / "checkpoint.pt",
                                       tmp / "properties"), "properties")

        def terrain_map():
            from ctem.mapping import MapParams, run_map  # as the stages above: when the demo runs

            return run_map(col, tmp / "maps", trials=["trial_000"],
                           params=MapParams(properties=tmp / "properties" / "fit" / "properties.json"))

        _stage("terrain map of trial_000 from the propagated labels, with N and phi", "maps", terrain_map, "map")

        def html_report():
            from ctem.report import ReportParams, run_report  # as the stages above: when the demo runs

            inputs = [col, tmp / "dataset", tmp / "benchmark", tmp / "properties", tmp / "maps"]
            return run_report(inputs, tmp / "report", params=ReportParams())

        _stage("report: one offline HTML page of all of it", "report/index.html", html_report, "report")
    return report
