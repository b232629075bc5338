"""A CTEM-sized synthetic dataset: the paper's scale at 270x480.

The paper's CTEM: two campaigns of 26 and 24 trials; 2,375 samples split by trial 1,647 / 320 / 408 (train / val /
test); 500 images of 5 train trials partially labelled. This tool makes the synthetic counterpart with the stages
``ctem demo`` chains (synth -> propagate-labels -> make-partial -> build-splits), at ``--scale`` times the number of
trials (the trials keep their length: cost and disk grow linearly with the scale):

    python tools/make_ctem_sized.py OUT [--scale 1.0] [--seed 0] [--height 270] [--width 480] [--workers 2]

The same as commands (scale 1, seed 0; FRAMES and PARTIAL_FRAMES below; N = 26 - 5 = 21)::

    ctem synth OUT/parts/campaign1 --trials 21 --frames 100 --height 270 --width 480 --seed 0
    ctem synth OUT/parts/campaign1-partial --trials 5 --frames 240 --height 270 --width 480 --seed 0 --first-trial 21
    ctem synth OUT/parts/campaign2 --trials 24 --frames 100 --height 270 --width 480 --seed 1 --first-trial 26
    # join: OUT/collection = classes.json + every part's trials/* (hard links)
    ctem propagate-labels OUT/collection --workers 2
    ctem make-partial OUT/collection --trial trial_021 ... --trial trial_025 --per-class --seed 0
    ctem build-splits OUT/collection OUT/dataset --ratios 0.694,0.135,0.171 \\
        --partial-trials trial_021,trial_022,trial_023,trial_024,trial_025

Campaign 2 is drawn from the next seed, numbered on from campaign 1 (``--first-trial``), so the parts join into one
collection without renaming anything. The partially labelled trials are longer: the paper's 500 partial images
come from 5 trials, its ~1,900 fully labelled ones from 45. ``build-splits`` thins near-duplicate frames (the camera
must move 5 cm or turn 3 degrees, block SSIM at most 0.95): about 0.42 of the frames of a 5 Hz trial stay
(``KEEP_RATE``), hence the trials' lengths (5,700 frames in all).

Cost: every step is linear in the frames (synth and propagate-labels in frames x pixels; build-splits' cross-trial
near-duplicate search n log n in the samples). Measured at scale 0.1 (5 trials, 570 frames of 270x480) on the
shared 2-core machine (load 5-9 from other work): 5.7 min and 277 MiB, of which the dataset 50 MiB; projected
to scale 1 (5,700 frames): about an hour there (less on an idle machine: synth, the bulk, renders a 270x480
frame in about 0.3 s a core), 2.7 GiB, dataset 0.5 GiB. The parts and the collection share their files (hard
links).

Resumable: every step's output appears whole or not at all (parts, collection and dataset are written atomically;
propagate-labels goes by batches of trials, make-partial and build-splits at once), ``OUT/plan.txt`` records the
plan and ``OUT/steps.tsv`` each finished step (seconds, bytes). Run the same command again after a stop and it goes
on where it stopped; a different plan for an existing OUT is refused, and so is an OUT that this tool did not make
(``--overwrite`` starts afresh).

Prints the time and the disk of each step, the counts got against the targets, and at a scale below 1 the
projection to scale 1 (linear in the frames rendered).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from rich.console import Console
from rich.table import Table

CAMPAIGNS = (26, 24)  #: trials per campaign (the paper's spring and fall 2019)
PARTIAL_TRIALS = 5  #: of campaign 1, partially labelled (train only)
TARGET = {"samples": 2375, "train": 1647, "val": 320, "test": 408, "partial": 500}  #: the paper's counts
RATIOS = (0.694, 0.135, 0.171)  #: 1647 / 320 / 408 of 2375
KEEP_RATE = 0.42  #: share of a trial's frames that build-splits keeps (238 of 570 at scale 0.1, seed 0)
FRAMES = 100  #: per fully labelled trial: 45 trials x 100 x KEEP_RATE ~ 1,890
PARTIAL_FRAMES = 240  #: per partially labelled trial: 5 x 240 x KEEP_RATE ~ 500
PROPAGATE_BATCH = 6  #: trials per propagate-labels call (the unit of resumption)


@dataclass(frozen=True)
class Plan:
    """Everything the output depends on (``OUT/plan.txt``)."""

    scale: float
    seed: int
    height: int
    width: int
    frames: int
    partial_frames: int
    key_every: int

    @property
    def campaigns(self) -> tuple[int, int]:
        return tuple(max(1, round(n * self.scale)) for n in CAMPAIGNS)  # type: ignore[return-value]

    @property
    def partial(self) -> int:
        return max(1, round(PARTIAL_TRIALS * self.scale))

    def parts(self) -> list[tuple[str, int, int, int, int]]:
        """(name, seed, first trial, trials, frames) of each synth run."""
        c1, c2 = self.campaigns
        full1 = c1 - self.partial
        if full1 + c2 < 3:
            raise SystemExit(f"scale {self.scale}: {full1 + c2} fully labelled trial(s); build-splits needs val and "
                             "test trials of their own and one for train: use a larger --scale")
        parts = [("campaign1", self.seed, 0, full1, self.frames),
                 ("campaign1-partial", self.seed, full1, self.partial, self.partial_frames),
                 ("campaign2", self.seed + 1, c1, c2, self.frames)]
        return [p for p in parts if p[3] > 0]

    def frames_total(self) -> int:
        return sum(p[3] * p[4] for p in self.parts())

    def partial_ids(self) -> list[str]:
        from ctem.synth.generate import trial_id

        full1 = self.campaigns[0] - self.partial
        return [trial_id(i) for i in range(full1, full1 + self.partial)]

    def text(self) -> str:
        return "".join(f"{k} = {v}\n" for k, v in asdict(self).items())


def disk_bytes(path: Path) -> int:
    """Bytes on disk under ``path``, each hard-linked file once."""
    seen, total = set(), 0
    for root, _dirs, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(root, f))
            if (st.st_dev, st.st_ino) not in seen:
                seen.add((st.st_dev, st.st_ino))
                total += st.st_blocks * 512
    return total


def _gib(n: float) -> str:
    return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


class Steps:
    """``OUT/steps.tsv``: the finished steps (name, seconds, bytes of OUT after it), appended one line at a time."""

    def __init__(self, out: Path) -> None:
        self.path = out / "steps.tsv"
        self.done: dict[str, tuple[float, int]] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                name, sec, size = line.split("\t")
                self.done[name] = (float(sec), int(size))

    def add(self, name: str, seconds: float, size: int) -> None:
        self.done[name] = (seconds, size)
        with open(self.path, "a") as f:
            f.write(f"{name}\t{seconds:.1f}\t{size}\n")
            f.flush()
            os.fsync(f.fileno())


def start(out: Path, plan: Plan, overwrite: bool) -> None:
    """Create OUT with its plan, or check that an existing OUT was made by this tool with this plan."""
    from ctem.io.atomic import atomic_file

    plan_file = out / "plan.txt"
    if out.exists() and overwrite:
        shutil.rmtree(out)
    if out.exists():
        if not plan_file.is_file():
            raise SystemExit(f"{out}: exists and was not made by this tool (no plan.txt); pass --overwrite to "
                             "replace it")
        if plan_file.read_text() != plan.text():
            raise SystemExit(f"{out}: made with another plan:\n{plan_file.read_text()}pass the same options to resume, "
                             "or --overwrite to start afresh")
        return
    out.mkdir(parents=True)
    with atomic_file(plan_file) as tmp:
        tmp.write_text(plan.text())


def join_parts(out: Path, parts: list[Path]) -> None:
    """OUT/collection: the parts' class map and trial folders, hard-linked (the parts stay, no copy)."""
    from ctem.io.atomic import atomic_dir

    with atomic_dir(out / "collection") as tmp:
        shutil.copy2(parts[0] / "classes.json", tmp / "classes.json")
        (tmp / "trials").mkdir()
        for part in parts:
            if (part / "classes.json").read_bytes() != (parts[0] / "classes.json").read_bytes():
                raise SystemExit(f"{part}: another class map than {parts[0]}")
            for trial in sorted((part / "trials").iterdir()):
                shutil.copytree(trial, tmp / "trials" / trial.name, copy_function=os.link)


def make(out: Path, plan: Plan, workers: int, overwrite: bool = False, console: Console | None = None) -> dict:
    """Make (or go on making) the dataset in ``out``; returns the counts, times and disk."""
    from ctem.io.layout import Collection
    from ctem.labels.partial import PartialParams, make_partial_collection
    from ctem.labels.propagation import PropagationParams, propagate_collection
    from ctem.splits import SplitParams, build_splits
    from ctem.synth.generate import SynthParams, synth_collection

    console = console or Console(quiet=True)
    start(out, plan, overwrite)
    steps = Steps(out)

    def step(name: str, fn) -> None:
        if name in steps.done:
            console.print(f"[dim]{name}: done earlier ({steps.done[name][0]:.0f} s)[/dim]")
            return
        console.print(f"[bold cyan]{name}[/bold cyan]")
        t0 = time.perf_counter()
        fn()
        steps.add(name, time.perf_counter() - t0, disk_bytes(out))

    part_dirs = []
    for name, seed, first, trials, frames in plan.parts():
        d = out / "parts" / name
        part_dirs.append(d)
        params = SynthParams(trials=trials, frames=frames, height=plan.height, width=plan.width, seed=seed,
                             key_every=plan.key_every, workers=workers, first_trial=first)
        step(f"synth {name}: {trials} trials x {frames} frames", lambda d=d, p=params: synth_collection(d, params=p))
    step("join the parts into one collection", lambda: join_parts(out, part_dirs))
    col = out / "collection"
    trials = Collection.open(col).trial_ids()
    for b in range(0, len(trials), PROPAGATE_BATCH):
        batch = trials[b : b + PROPAGATE_BATCH]
        step(f"propagate-labels {batch[0]}..{batch[-1]}",
             lambda batch=batch: propagate_collection(col, params=PropagationParams(workers=max(1, workers)),
                                                      trials=batch))
    partial = plan.partial_ids()
    step(f"make-partial {', '.join(partial)}",
         lambda: make_partial_collection(col, params=PartialParams(source="labels", per_class=True, seed=plan.seed),
                                         trials=partial))
    step("build-splits", lambda: build_splits(col, out / "dataset",
                                              params=SplitParams(ratios=RATIOS, partial_trials=tuple(partial),
                                                                 seed=plan.seed)))
    return summary(out, plan, steps)


def summary(out: Path, plan: Plan, steps: Steps) -> dict:
    """Counts of the dataset (from its splits.json) against the targets, the steps' times and disk."""
    import json

    splits = json.loads((out / "dataset" / "splits.json").read_text())
    rows = splits["trials"]
    images = {s: sum(r["kept"] for r in rows if r["split"] == s) for s in ("train", "val", "test")}
    return {
        "images": images,
        "samples": sum(images.values()),
        "partial": sum(r["kept"] for r in rows if r["kind"] == "partial"),
        "trials": {s: sum(1 for r in rows if r["split"] == s) for s in ("train", "val", "test")},
        "partial_trials": sorted(r["trial"] for r in rows if r["kind"] == "partial"),
        "partial_splits": sorted({r["split"] for r in rows if r["kind"] == "partial"}),
        "frames": sum(r["frames"] for r in rows),
        "steps": dict(steps.done),
        "seconds": sum(s for s, _ in steps.done.values()),
        "disk": disk_bytes(out),
        "disk_dataset": disk_bytes(out / "dataset"),
    }


def show(result: dict, plan: Plan, console: Console) -> None:
    steps = Table(title="steps")
    for c in ("step", "seconds", "disk of OUT after it"):
        steps.add_column(c, justify="left" if c == "step" else "right")
    for name, (sec, size) in result["steps"].items():
        steps.add_row(name, f"{sec:.0f}", _gib(size))
    console.print(steps)
    s = plan.scale
    counts = Table(title=f"counts at scale {s:g} (target: the paper's counts x {s:g})")
    for c in ("", "train", "val", "test", "samples", "partial images", "trials (train/val/test)"):
        counts.add_column(c, justify="left" if c == "" else "right")
    img, tr = result["images"], result["trials"]
    counts.add_row("got", str(img["train"]), str(img["val"]), str(img["test"]), str(result["samples"]),
                   str(result["partial"]), f"{tr['train']}/{tr['val']}/{tr['test']}")
    counts.add_row("target", *(f"{TARGET[k] * s:.0f}" for k in ("train", "val", "test", "samples", "partial")), "")
    total = result["samples"]
    counts.add_row("share", *(f"{img[k] / total:.3f}" for k in ("train", "val", "test")), "", "", "")
    counts.add_row("target share", *(f"{r:.3f}" for r in RATIOS), "", "", "")
    console.print(counts)
    console.print(f"partial trials {', '.join(result['partial_trials'])} in {', '.join(result['partial_splits'])}; "
                  f"{result['frames']} frames rendered, {total / max(1, result['frames']):.2f} kept per frame; "
                  f"total {result['seconds'] / 60:.1f} min, OUT {_gib(result['disk'])} (dataset "
                  f"{_gib(result['disk_dataset'])})")
    if s < 1:
        full = dataclasses.replace(plan, scale=1.0).frames_total()
        f = full / result["frames"]
        console.print(f"projected to scale 1 ({full} frames, x{f:.3g}, linear in the frames): "
                      f"{result['seconds'] * f / 60:.0f} min on this machine, {result['samples'] * f:.0f} samples, "
                      f"OUT {_gib(result['disk'] * f)}, dataset {_gib(result['disk_dataset'] * f)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of the paper's trials (1: 26 + 24)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--frames", type=int, default=FRAMES, help="frames per fully labelled trial")
    ap.add_argument("--partial-frames", type=int, default=PARTIAL_FRAMES, help="frames per partially labelled trial")
    ap.add_argument("--key-every", type=int, default=10, help="key frame (annotation) every N frames")
    ap.add_argument("--workers", type=int, default=2, help="processes for synth and propagate-labels")
    ap.add_argument("--overwrite", action="store_true", help="remove OUT and start afresh")
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args(argv)
    if not (0 < args.scale <= 1.0) or not math.isfinite(args.scale):
        ap.error(f"--scale must be in (0, 1], got {args.scale}")
    for name in ("frames", "partial_frames", "key_every", "height", "width"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    plan = Plan(args.scale, args.seed, args.height, args.width, args.frames, args.partial_frames, args.key_every)
    console = Console(highlight=False, quiet=args.quiet)
    from ctem.console import set_quiet
    from ctem.errors import CtemError

    set_quiet(args.quiet)  # the stages' own messages and progress bars

    try:
        result = make(args.out, plan, args.workers, args.overwrite, console)
    except CtemError as e:
        console.print(f"[red]error:[/red] {e}", highlight=False)
        return 1
    show(result, plan, Console(highlight=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
