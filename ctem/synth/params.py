"""The parameters and the report of ``ctem synth`` (a light module: the command line reads its options here
without loading the renderer)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ctem.compute import available_cpus
from ctem.stage import ParamError, Params, Report, not_in_json, param

MAX_CLOCK_OFFSET = 0.5  # s; the rover path is padded by it
BIG_JOB_PIXELS = 20_000_000  # trials x frames x pixels from which worker processes pay for their start
MAX_FRAME_PIXELS = 4096 * 4096
"""Most pixels (height x width) of a synthetic frame: rendering takes about 150 bytes per pixel (0.9 GB at
1920x1080), so 4096x4096 needs about 2.5 GB; larger sizes are refused before anything is allocated."""


@dataclass(frozen=True)
class SynthParams(Params):
    """What ``ctem synth`` makes: how many trials and frames, at what size, from which seed."""

    trials: int = param(2, "Number of trials (each re-arranges the yard).", ge=1)
    frames: int = param(40, "Frames per trial (5 Hz).", ge=1)
    height: int = param(540, "Image height in pixels (height x width at most 4096 x 4096 pixels).", ge=16)
    width: int = param(960, "Image width in pixels (height x width at most 4096 x 4096 pixels).", ge=16)
    seed: int = param(0, "Random seed: same seed, same bytes.", ge=0)
    key_every: int = param(10, "Write an annotation (key frame) every N frames.", ge=1)
    sensor: str = param("realistic", "realistic (depth camera beside the colour camera, registration error, mixed "
                        "pixels, exposure skew, calibration error) or ideal (exact registration).",
                        choices=("realistic", "ideal"))
    clock_offset: float = param(0.0, "Camera clock lag behind mocap, seconds (within +-0.5).", ge=-MAX_CLOCK_OFFSET,
                                le=MAX_CLOCK_OFFSET)
    workers: int | None = param(None, "Processes rendering whole trials in parallel (0: in this process; "
                                "default: one per core for big jobs, else 0); the bytes do not depend on it.",
                                ge=0, optional=True, record=False)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)
    first_trial: int = param(0, "Index of the first trial: ids and draws go on from there (trial_NNN is the same "
                             "trial whatever the first), so that collections of one seed join without clashes.", ge=0)

    def cross_check(self) -> None:
        if self.height * self.width > MAX_FRAME_PIXELS:
            raise ParamError("height", f"{self.height} x width {self.width} is {self.height * self.width} pixels per "
                             f"frame, more than the limit of {MAX_FRAME_PIXELS} (4096 x 4096)")

    def resolved_workers(self) -> int:
        """Worker processes to use: ``workers``, or by default some only where their start (about 2 s) pays."""
        if self.workers is not None:
            return min(self.workers, self.trials)
        big = self.trials * self.frames * self.height * self.width >= BIG_JOB_PIXELS
        return min(available_cpus(), self.trials) if big else 0


@dataclass
class SynthReport(Report):
    """What ``ctem synth`` wrote."""

    path: Path = not_in_json()
    trial_ids: list[str] = field(default_factory=list)
    frames: int = 0
    height: int = 0
    width: int = 0


__all__ = ["BIG_JOB_PIXELS", "MAX_CLOCK_OFFSET", "MAX_FRAME_PIXELS", "SynthParams", "SynthReport"]
