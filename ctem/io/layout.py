"""The collection layout on disk.

::

    COLLECTION/
      classes.json                         class map (schema classes)
      trials/<trial>/recording.h5          one recording per trial (see ctem.io.recording)
      trials/<trial>/annotations/<frame>.png   key-frame label maps by a person (index PNG, 255 = unlabelled)
      trials/<trial>/ground_truth/<frame>.png  synthetic data only: exact labels of every frame
      trials/<trial>/labels/<frame>.png        propagated labels (ctem propagate-labels)
      trials/<trial>/confidence/<frame>.png    their confidence (0-255 = [0, 1])
      trials/<trial>/propagation.json          propagation report
      trials/<trial>/partial/<frame>.png       partial labels (ctem make-partial)
      trials/<trial>/partial.json              partial-label report
      trials/<trial>/import.json               imported trials: the source of every frame (schema import)
      trials/<trial>/clock_offset.json         ctem estimate-clock-offset --store: estimate and curve (+ .png)

Image-only trials (``ctem import-images``: labelled image sets without depth or poses) have no
``recording.h5``; instead::

      trials/<trial>/images/<frame>.png        RGB image of the frame (sizes may differ between frames)
      trials/<trial>/annotations/<frame>.png   its full label map, same size
      trials/<trial>/import.json               kind "images": source image, mask and crop of every frame

Every frame of an image-only trial is labelled; consumers that need depth or poses skip such trials,
those that need images and labels (build-splits with ``annotations`` as the label source, training)
read ``images/`` where a recording trial reads ``recording.h5``. ``Trial.image_only`` tells them apart.

``<frame>`` is the frame index in the recording (or the image set), as 6 digits (``000042``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.names import plain_name

log = logging.getLogger(__name__)

LABEL_FOLDERS = ("annotations", "ground_truth", "labels", "confidence", "partial")
LABEL_SOURCES = ("labels", "annotations", "ground_truth")
"""The folders of full label maps a stage may read (``--label-source``), in the order a stage that picks one
itself prefers them: propagated labels, then a person's annotations, then (synthetic data) the ground truth."""
IMAGE_FOLDER = "images"  # image-only trials: RGB frames


def frame_name(index: int) -> str:
    """The file stem of frame ``index``: 6 digits."""
    return f"{int(index):06d}"


def frame_index(stem: str) -> int:
    """Inverse of :func:`frame_name` (raises CtemError on a stem that is not 6 digits)."""
    if len(stem) != 6 or not stem.isdigit():
        raise CtemError(f"{stem!r} is not a frame name (6 digits, e.g. 000042)")
    return int(stem)


@dataclass(frozen=True)
class Trial:
    """Paths of one trial of a collection."""

    collection: Collection
    id: str

    @property
    def dir(self) -> Path:
        return self.collection.root / "trials" / self.id

    @property
    def recording_path(self) -> Path:
        return self.dir / "recording.h5"

    @property
    def image_only(self) -> bool:
        """True for a trial of ``images/`` + ``annotations/`` without a recording (ctem import-images)."""
        return not self.recording_path.exists() and (self.dir / IMAGE_FOLDER).is_dir()

    def folder(self, kind: str) -> Path:
        """``annotations``, ``ground_truth``, ``labels``, ``confidence``, ``partial`` (or ``images``)."""
        if kind not in LABEL_FOLDERS and kind != IMAGE_FOLDER:
            raise CtemError(f"unknown label folder {kind!r} (one of {', '.join(LABEL_FOLDERS)})")
        return self.dir / kind

    def frame_path(self, kind: str, index: int) -> Path:
        return self.folder(kind) / f"{frame_name(index)}.png"

    def frames_in(self, kind: str) -> list[int]:
        """Sorted frame indices that have a PNG in folder ``kind`` (empty if the folder is absent)."""
        folder = self.folder(kind)
        if not folder.is_dir():
            return []
        out = []
        for p in folder.glob("*.png"):
            try:
                out.append(frame_index(p.stem))
            except CtemError:
                raise CtemError(f"{p}: file name is not a 6-digit frame index") from None
        return sorted(out)


@dataclass(frozen=True)
class Collection:
    """A ctem collection: a class map and trials."""

    root: Path

    @classmethod
    def open(cls, root: Path | str) -> Collection:
        root = Path(root)
        if not root.is_dir():
            raise CtemError(f"{root}: no such collection folder")
        if not (root / "classes.json").is_file():
            raise CtemError(f"{root}: not a ctem collection (no classes.json)")
        if not (root / "trials").is_dir():
            raise CtemError(f"{root}: not a ctem collection (no trials/ folder)")
        return cls(root)

    @property
    def classes_path(self) -> Path:
        return self.root / "classes.json"

    @property
    def classes(self) -> ClassMap:
        return ClassMap.load(self.classes_path)

    def trial_ids(self) -> list[str]:
        return sorted(p.name for p in (self.root / "trials").iterdir() if p.is_dir() and not p.name.startswith("."))

    def trial(self, trial_id: str) -> Trial:
        plain_name(trial_id, "trial id", str(self.root))  # never a path out of trials/ (an option, a task.json)
        t = Trial(self, trial_id)
        if not t.dir.is_dir():
            raise CtemError(f"{self.root}: no trial {trial_id!r} (has {', '.join(self.trial_ids()) or 'none'})")
        return t

    def trials(self, ids: list[str] | None = None) -> list[Trial]:
        """The named trials (all when ``ids`` is empty or None)."""
        return [self.trial(i) for i in (ids or self.trial_ids())]

    def recorded_trials(self, ids: list[str] | None = None, *, stage: str = "this command") -> list[Trial]:
        """The named trials, or every trial with a recording, for a stage that needs depth and poses.

        Image-only trials (``ctem import-images``) are skipped with a one-line notice each; naming one is an
        error, and so is a collection without any recorded trial.
        """

        if ids:
            chosen = self.trials(list(ids))
            for t in chosen:
                if t.image_only:
                    raise CtemError(f"{t.dir}: trial {t.id} is image-only (no recording.h5: no depth or poses); "
                                    f"{stage} needs a recorded trial")
            return chosen
        chosen = []
        for t in self.trials():
            if t.image_only:
                log.info(f"{t.dir}: trial {t.id} is image-only (no recording): skipped by {stage}")
            else:
                chosen.append(t)
        if not chosen:
            raise CtemError(f"{self.root}: no trial with a recording (recording.h5)")
        return chosen
