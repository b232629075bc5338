"""The pictures of a trial page: per frame shown its thumbnail and a picture per layer of the viewer (colour,
depth, confidence, labels, partial labels, error against the ground truth), at the size the page shows them.

Files: ``<trial>/<layer>/<frame>.jpg|png`` beside the trial page (``<trial>`` the trial's safe name)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb
from ctem.io.layout import IMAGE_FOLDER, frame_name
from ctem.io.recording import Recording
from ctem.report import images
from ctem.report.safe import inside
from ctem.report.trials import TrialInfo


class _Frames:
    """Writes the pictures of the frames shown of one trial."""

    def __init__(self, info: TrialInfo, classes: ClassMap, out: Path, params: Any):
        self.info, self.classes, self.out, self.params = info, classes, out, params
        self.colors = classes.colors()
        self.ignore = classes.ignore_index
        self.depth_range: tuple[float, float] | None = None
        self.size: tuple[int, int] | None = None

    def _label(self, kind: str, frame: int) -> np.ndarray | None:
        if kind not in self.info.have or frame not in self.info.have[kind]:
            return None
        path = self.info.trial.frame_path(kind, frame)
        if not inside(path, self.info.trial.collection.root):
            self.info.problems.append(f"{path}: a link that leads outside the collection: not shown")
            return None
        try:
            return read_label(path, classes=None if kind == "confidence" else self.classes)
        except CtemError as e:
            self.info.problems.append(str(e))
            return None

    def depth_scale_of(self, rec: Recording | None) -> None:
        """A fixed depth range for the trial (2nd-98th percentile of three frames), so colours do not flicker."""
        if rec is None or not self.info.shown:
            return
        picks = sorted({self.info.shown[0], self.info.shown[len(self.info.shown) // 2], self.info.shown[-1]})
        vals = np.concatenate([d[d > 0] for d in (rec.depth(i) for i in picks)] + [np.zeros(0, np.float32)])
        if vals.size:
            lo, hi = np.percentile(vals, [2, 98])
            self.depth_range = (float(lo), float(max(hi, lo + 1e-3)))

    def write(self, frame: int, color: np.ndarray, depth: np.ndarray | None) -> dict[str, Any]:
        """Write every layer of ``frame``; returns the layers written and the accuracy against ground truth."""
        p, ignore, colors = self.params, self.ignore, self.colors
        h, w = color.shape[:2]
        size = images.scaled_size((h, w), p.frame_width)
        stem = frame_name(frame)
        d = self.out
        done: dict[str, Any] = {"layers": [], "accuracy": None, "size": size}
        label = self._label(self.info.label_source, frame) if self.info.label_source else None
        conf = self._label("confidence", frame)
        partial = self._label("partial", frame)
        truth = self._label("ground_truth", frame) if self.info.label_source != "ground_truth" else None
        shapes_ok = True
        for name, arr in (("label", label), ("confidence", conf), ("partial", partial), ("ground truth", truth)):
            if arr is not None and arr.shape != (h, w):
                self.info.problems.append(f"{self.info.trial.dir}: frame {stem}: {name} is {arr.shape[1]}x"
                                          f"{arr.shape[0]}, the frame {w}x{h}: not shown")
                shapes_ok = False
        if not shapes_ok:
            label = conf = partial = truth = None
        tw = images.scaled_size((h, w), p.thumb_width)
        done["thumb"] = tw
        thumb = images.blend(color, label, colors, ignore, 0.35)
        images.write(d / "thumb" / f"{stem}.jpg", images.jpeg_bytes(thumb, tw, p.thumb_quality))
        images.write(d / "color" / f"{stem}.jpg", images.jpeg_bytes(color, size, p.jpeg_quality))
        done["layers"].append("color")
        if depth is not None and self.depth_range is not None:
            lo, hi = self.depth_range
            rgb = images.colormap((depth - lo) / (hi - lo), invalid=depth <= 0)
            images.write(d / "depth" / f"{stem}.jpg", images.jpeg_bytes(rgb, size, p.jpeg_quality))
            done["layers"].append("depth")
        if conf is not None:
            rgb = images.colormap(conf, invalid=None if label is None else label == ignore)
            images.write(d / "confidence" / f"{stem}.jpg", images.jpeg_bytes(rgb, size, p.jpeg_quality))
            done["layers"].append("confidence")
        if label is not None:
            images.write(d / "label" / f"{stem}.png", images.label_png(label, colors, ignore, size))
            done["layers"].append("label")
        if partial is not None:
            images.write(d / "partial" / f"{stem}.png", images.label_png(partial, colors, ignore, size))
            done["layers"].append("partial")
        if label is not None and truth is not None:
            data, acc = images.error_png(label, truth, ignore, size)
            images.write(d / "error" / f"{stem}.png", data)
            done["layers"].append("error")
            done["accuracy"] = acc
        return done


def write_trial_pictures(info: TrialInfo, classes: ClassMap, out: Path, params: Any,
                         advance: Callable[[], None] | None = None) -> dict[int, dict[str, Any]]:
    """Write the pictures of every frame shown (threads encode, the recording is read in order)."""
    writer = _Frames(info, classes, out, params)
    results: dict[int, dict[str, Any]] = {}
    rec = Recording(info.trial.recording_path) if not info.image_only and info.trial.recording_path.is_file() else None
    try:
        writer.depth_scale_of(rec)

        def load(frame: int) -> tuple[np.ndarray, np.ndarray | None]:
            if rec is not None:
                return rec.color(frame), rec.depth(frame)
            path = info.trial.frame_path(IMAGE_FOLDER, frame)
            if not inside(path, info.trial.collection.root):
                raise CtemError(f"{path}: a link that leads outside the collection {info.trial.collection.root}")
            return read_rgb(path), None

        workers = max(1, int(params.workers or 1))
        if workers == 1:
            for f in info.shown:
                results[f] = writer.write(f, *load(f))
                if advance:
                    advance()
        else:
            with ThreadPoolExecutor(workers) as pool:
                pending = []
                for f in info.shown:
                    pending.append((f, pool.submit(writer.write, f, *load(f))))
                    if len(pending) > 2 * workers:
                        g, fut = pending.pop(0)
                        results[g] = fut.result()
                        if advance:
                            advance()
                for g, fut in pending:
                    results[g] = fut.result()
                    if advance:
                        advance()
    finally:
        if rec is not None:
            rec.close()
    for r in results.values():
        r["depth_range"] = writer.depth_range
    return results


__all__ = ["write_trial_pictures"]
