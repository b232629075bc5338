"""Starting a training from another run's weights (``TrainConfig.init``): a network trained on one dataset (the
synthetic yard, say) as the start of training on another (real terrain, whose classes may differ).

The checkpoint is read as every checkpoint from elsewhere is (:func:`ctem.seg.checkpoint.read_checkpoint`:
``weights_only``, its fields checked, one line naming the file), and must be of the same network with the same
options. Its classes need not be the network's: along the axes whose length is the class count (found by
building the network for two class counts, :func:`class_axes`: the classifier's rows, or the second axis of a
transposed convolution), entries are matched by class name. A class the checkpoint lacks keeps the seeded random
start; a class of the checkpoint's that this dataset lacks is dropped.
Every other tensor is copied and must have the network's shape. The optimiser, its schedule and the epochs start
afresh: a start, not a resume (``train(resume=True)`` is that).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ctem.errors import CtemError
from ctem.seg.checkpoint import CHECKPOINT_FORMAT, load_state, read_checkpoint, short_repr

MAX_NAME = 200  # longest class name read from a checkpoint


def file_digest(path: Path | str) -> str:
    """The first 16 hex digits of the SHA-256 of ``path``'s bytes (which weights a run started from)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def _class_names(ckpt: dict[str, Any], path: Path) -> list[str]:
    names = ckpt.get("class_names")
    if (not isinstance(names, list) or len(names) != ckpt["num_classes"]
            or not all(isinstance(n, str) and 0 < len(n) <= MAX_NAME for n in names) or len(set(names)) != len(names)):
        raise CtemError(f"{path}: field class_names must be {ckpt['num_classes']} distinct names (num_classes), one "
                        "per class: a checkpoint of ctem train has them")
    return names


def class_axes(rebuild: Callable[[int], Any], k: int) -> dict[str, list[int]]:
    """The network's per-class tensors: name -> the axes whose length is the class count, found by building it
    for ``k`` and ``k + 1`` classes (``rebuild(n)``) and comparing the shapes."""
    a, b = rebuild(k).state_dict(), rebuild(k + 1).state_dict()
    return {n: [i for i, (x, y) in enumerate(zip(a[n].shape, b[n].shape, strict=True)) if x != y]
            for n in a if tuple(a[n].shape) != tuple(b[n].shape)}


def _put(out: Any, part: Any, axes: list[int], index: Any) -> Any:
    """``out`` with ``part`` written at ``index`` along each of ``axes`` (the other entries kept)."""
    if not axes:
        return part
    inner = _put(out.index_select(axes[0], index), part, axes[1:], index)
    return out.index_copy(axes[0], index, inner)


def warm_start(model: Any, path: Path | str, class_names: list[str], model_name: str, options: dict[str, Any],
               rebuild: Callable[[int], Any]) -> dict[str, Any]:
    """Load the weights of checkpoint ``path`` into ``model`` (a fresh network ``model_name`` with ``options`` for
    the classes ``class_names``; ``rebuild(n)`` builds it for n classes), classes matched by name (see the module
    docstring). Returns what ``train.json`` records: the checkpoint, its digest, and the classes matched and
    started fresh."""
    import torch

    path = Path(path)
    ckpt = read_checkpoint(path, CHECKPOINT_FORMAT)
    theirs = _class_names(ckpt, path)
    cfg = ckpt["config"]
    if cfg.get("model") != model_name or (cfg.get("options") or {}) != (options or {}):
        raise CtemError(f"{path}: a checkpoint of {short_repr(cfg.get('model'))} with options "
                        f"{short_repr(cfg.get('options') or {})}, not of {model_name!r} with {options or {}}: init "
                        "needs the same network and options")
    own, given = model.state_dict(), ckpt["model_state"]
    k = len(class_names)
    source = [theirs.index(n) if n in theirs else None for n in class_names]
    mine_idx = torch.tensor([i for i, j in enumerate(source) if j is not None], dtype=torch.long)
    their_idx = torch.tensor([j for j in source if j is not None], dtype=torch.long)
    state = dict(given)
    for name, axes in class_axes(rebuild, k).items():
        t, mine = given.get(name), own[name]
        want = tuple(len(theirs) if i in axes else n for i, n in enumerate(mine.shape))
        if t is None or tuple(t.shape) != want:
            continue  # load_state names the missing key or the wrong shape
        part = t
        for a in axes:
            part = part.index_select(a, their_idx)
        state[name] = _put(mine.detach().clone(), part.to(mine.dtype), axes, mine_idx)
    load_state(model, state, path, model_name)
    return {"checkpoint": str(path), "sha256": file_digest(path),
            "classes_matched": [n for n, j in zip(class_names, source, strict=True) if j is not None],
            "classes_fresh": [n for n, j in zip(class_names, source, strict=True) if j is None]}


__all__ = ["class_axes", "file_digest", "warm_start"]
