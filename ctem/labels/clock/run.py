"""Clock offsets of a collection's trials: estimated, and with ``store`` written into each recording
(atomically) with a report (``clock_offset.json``) and a picture of the consistency curve beside it."""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.layout import Collection
from ctem.io.recording import Recording, rewrite_recording
from ctem.io.schema import write_json
from ctem.labels.clock.estimate import WEAK, ClockOffsetEstimate, estimate_clock_offset
from ctem.labels.clock.params import ClockOffsetParams
from ctem.stage import Report, not_in_json

log = logging.getLogger(__name__)

REPORT_SCHEMA = "clock_offset"
REPORT_NAME = "clock_offset.json"
PLOT_NAME = "clock_offset.png"


def store_clock_offset(path: Path | str, offset: float) -> None:
    """Set ``/camera`` attribute ``clock_offset`` of the recording at ``path``, atomically.

    The file is copied to a temporary sibling, the copy is modified (:func:`set_clock_offset`) and checked by
    opening it as a recording, and only then renamed onto ``path``: a failure leaves the original untouched.
    """
    path = Path(path)
    if not np.isfinite(offset):
        raise CtemError(f"{path}: refusing to store a non-finite clock offset ({offset})")
    rewrite_recording(path, lambda tmp: set_clock_offset(tmp, offset))


def set_clock_offset(path: Path, offset: float) -> None:
    """Set the ``clock_offset`` attribute in the HDF5 file at ``path`` in place (no checks, not atomic)."""
    with h5py.File(path, "r+") as f:
        f["camera"].attrs["clock_offset"] = float(offset)


def plot_estimate(est: ClockOffsetEstimate, path: Path | str, title: str = "") -> None:
    """A picture of the consistency curve (coarse and fine) with the estimate and its 95 % interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
    ax.plot(est.grid * 1e3, est.grid_scores, "o-", ms=3, color="#4c72b0", label="coarse (start tau)")
    ax2 = ax.twinx()
    ax2.plot(est.fine * 1e3, est.fine_scores, "-", color="#dd8452", label=f"fine (tau {est.tau:.3f})")
    lo, hi = est.interval95
    ax.axvspan(lo * 1e3, hi * 1e3, color="#55a868", alpha=0.25, label="95 % interval")
    ax.axvline(est.offset * 1e3, color="#55a868", lw=1.5)
    ax.set_xlabel("clock offset (ms), mocap = camera + offset")
    ax.set_ylabel("consistency (coarse)")
    ax2.set_ylabel("consistency (fine)")
    ax.set_title(title or f"clock offset {est.offset * 1e3:.1f} +- {est.stderr * 1e3:.1f} ms")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="lower center")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


@dataclass
class TrialClockOffset(Report):
    """One trial's estimate; :meth:`to_json` is what ``trials/<t>/clock_offset.json`` holds."""

    trial: str
    recording: str
    stored: bool
    estimate: ClockOffsetEstimate = not_in_json()

    def to_json(self) -> dict[str, Any]:
        return self.estimate.to_json(self.trial, self.recording, self.stored)


@dataclass
class ClockOffsetReport(Report):
    """The trials' estimates, in order."""

    trials: list[TrialClockOffset]


def estimate_trial_clock_offset(
    collection: Path | str, trial: str, *, params: ClockOffsetParams | None = None, store: bool = False
) -> TrialClockOffset:
    """Estimate the clock offset of one trial of a collection; with ``store``, write it into the recording
    (atomically) and write ``trials/<trial>/clock_offset.json`` and ``clock_offset.png`` beside it."""
    t = Collection.open(collection).trial(trial)
    with Recording(t.recording_path) as rec:
        est = estimate_clock_offset(rec, params=params)
    result = TrialClockOffset(trial, str(t.recording_path), store, est)
    if store:
        store_clock_offset(t.recording_path, est.offset)
        write_json(t.dir / REPORT_NAME, result.to_json(), REPORT_SCHEMA)
        plot_estimate(est, t.dir / PLOT_NAME, f"trial {trial}: clock offset {est.offset * 1e3:.1f} "
                                              f"+- {est.stderr * 1e3:.1f} ms")
    return result


def estimate_clock_offsets(
    collection: Path | str,
    *,
    params: ClockOffsetParams | None = None,
    trials: list[str] | None = None,
    store: bool = False,
) -> ClockOffsetReport:
    """Estimate (and with ``store``, store) the clock offset of the named trials (all trials with a recording
    when None); warn where the motion hardly constrains an offset or its peak is at the window's edge."""
    coll = Collection.open(collection)
    chosen = coll.recorded_trials(trials, stage="estimate-clock-offset")
    results = [estimate_trial_clock_offset(coll.root, t.id, params=params, store=store) for t in chosen]
    for r in results:
        e = r.estimate
        if 1.96 * e.stderr > WEAK:
            log.warning(f"trial {r.trial}: the motion hardly constrains the offset (standard error "
                        f"{e.stderr * 1e3:.1f} ms); a longer trial with turns or bumps pins it better")
        if e.at_edge:
            log.warning(f"trial {r.trial}: the peak is at the edge of the search window; the true offset may "
                        "lie outside (widen the search)")
    return ClockOffsetReport(results)


__all__ = ["PLOT_NAME", "REPORT_NAME", "REPORT_SCHEMA", "ClockOffsetReport", "TrialClockOffset",
           "estimate_clock_offsets", "estimate_trial_clock_offset", "plot_estimate", "set_clock_offset",
           "store_clock_offset"]
