"""Reading a segmentation checkpoint (``checkpoint.pt`` of ``ctem train``) from elsewhere, safely.

The file is loaded with ``torch.load(weights_only=True)``: tensors, dicts, lists and plain numbers and strings
only, so unpickling cannot run code. Anything else (a truncated file, a pickle of other objects, a file that is
not a checkpoint, a named pipe) is one line naming the file. The checkpoint's fields are checked before the
network is built, and its state dict against the network's: missing and unexpected keys, and tensors of another
shape, are named (a few of them) instead of torch's multi-line ``RuntimeError``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ctem.errors import CtemError
from ctem.io.inputs import regular_file

CHECKPOINT_FORMAT = "ctem-seg-checkpoint"
"""The ``format`` field of a checkpoint of ``ctem train``."""
REQUIRED = ("config", "num_classes", "model_state")
"""Fields without which a checkpoint cannot rebuild its network."""
SHOWN = 3  # keys named in a message; the rest are counted


def read_checkpoint(path: Path | str, fmt: str) -> dict[str, Any]:
    """The checkpoint dict of ``path``: a regular file that ``torch.load(weights_only=True)`` reads, whose
    ``format`` is ``fmt`` and that has the :data:`REQUIRED` fields; else a CtemError naming the file."""
    import torch

    path = Path(path)
    if path.is_dir():
        raise CtemError(f"{path}: a folder, not a ctem checkpoint (checkpoint.pt of ctem train)")
    if not path.exists():
        raise CtemError(f"{path}: checkpoint not found")
    regular_file(path, "checkpoint")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # torch's multi-line unpickling message would only confuse: say what the file is not
        raise CtemError(f"{path}: not a ctem checkpoint (checkpoint.pt of ctem train); it could not be read "
                        "as one (truncated, or not saved by ctem train?)") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != fmt:
        raise CtemError(f"{path}: not a ctem segmentation checkpoint (field format)")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise CtemError(f"{path}: not a complete ctem checkpoint: missing field(s) {', '.join(missing)}")
    if not isinstance(ckpt["config"], dict):
        raise CtemError(f"{path}: field config is not an object")
    n = ckpt["num_classes"]
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 255:
        raise CtemError(f"{path}: field num_classes must be an integer 1..255, got {short_repr(n)}")
    state = ckpt["model_state"]
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise CtemError(f"{path}: field model_state is not a state dict (names -> tensors)")
    return ckpt


def short_repr(v: Any) -> str:
    """``repr(v)`` cut to 60 characters: a value from a file from elsewhere, fit for a one-line message."""
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _names(keys: list[str]) -> str:
    shown = ", ".join(keys[:SHOWN])
    return shown + (f" and {len(keys) - SHOWN} more" if len(keys) > SHOWN else "")


def load_state(model: Any, state: dict[str, Any], path: Path | str, model_name: str = "") -> None:
    """``model.load_state_dict(state, strict=True)``, after checking the keys and tensor shapes: a mismatch (a
    checkpoint of another network, or of other options) is one line naming the file and a few keys."""
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    what = f" of {model_name}" if model_name else ""
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"missing keys {_names(missing)}")
        if unexpected:
            parts.append(f"unexpected keys {_names(unexpected)}")
        raise CtemError(f"{path}: field model_state does not fit the network{what} ({'; '.join(parts)}): "
                        "a checkpoint of another network or options?")
    wrong = [k for k in own if tuple(own[k].shape) != tuple(state[k].shape)]
    if wrong:
        k = wrong[0]
        raise CtemError(f"{path}: field model_state does not fit the network{what}: {k} has shape "
                        f"{tuple(state[k].shape)}, the network {tuple(own[k].shape)}"
                        + (f" ({len(wrong) - 1} more tensors differ)" if len(wrong) > 1 else ""))
    try:
        model.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError, TypeError) as e:
        raise CtemError(f"{path}: field model_state cannot be loaded ({' '.join(str(e).split())[:160]})") from None

RESUME = ("optimizer_state", "scheduler_state", "history", "epoch")
"""What a checkpoint needs besides the weights for a run to resume from it."""


def check_resumable(ckpt: dict[str, Any], path: Path | str) -> None:
    """A CtemError naming ``path`` and the fields missing for a resume (a checkpoint of ctem train has them)."""
    lacking = [k for k in RESUME if k not in ckpt]
    if lacking:
        raise CtemError(f"{path}: cannot resume: missing field(s) {', '.join(lacking)} (a checkpoint saved by ctem "
                        "train has them; train afresh with --overwrite)")


__all__ = ["CHECKPOINT_FORMAT", "RESUME", "check_resumable", "REQUIRED", "load_state", "read_checkpoint", "short_repr"]
