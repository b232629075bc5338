"""Mixed precision of training (``TrainConfig.amp``, CUDA only): the autocast context, the fp16 gradient scaler and
the optimiser step through it (:mod:`ctem.seg.train`, ``tools/bench_training.py``).

``bf16`` or ``fp16`` autocast of the forward pass and the loss (convolutions and matrix products in 16 bits, batch
norm, softmax and the loss in float32; weights, gradients and Adam's state stay float32; ``fp16`` scales the loss
against gradient underflow). It is exact enough for training these networks, where the step's noise (batch,
augmentation) dwarfs a 16-bit rounding (bf16 keeps 8 significant bits, fp16 11), but not for comparing runs bit for
bit: an amp run is reproducible on one GPU model and software stack, yet differs from the float32 run and from amp
on other hardware. Keep ``off`` for the determinism checks and for numbers to be compared with float32 ones.
"""

from __future__ import annotations

import contextlib
from typing import Any

import torch


def autocast_context(amp: str, device: torch.device) -> Any:
    """The autocast context of ``amp`` on ``device`` (a no-op context for ``off``)."""
    if amp == "off":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16 if amp == "bf16" else torch.float16)


def grad_scaler() -> Any:
    """A CUDA gradient scaler (``torch.amp.GradScaler`` where torch has it, else its older home)."""
    if hasattr(torch.amp, "GradScaler"):
        return torch.amp.GradScaler("cuda")
    return torch.cuda.amp.GradScaler()  # pragma: no cover - torch < 2.3


def optimizer_step(loss: torch.Tensor, optimizer: torch.optim.Optimizer, scaler: Any | None) -> None:
    """Gradients of ``loss`` and one optimiser step, through the fp16 gradient scaler when there is one."""
    optimizer.zero_grad(set_to_none=True)
    if scaler is not None:
        scaler.scale(loss).backward()
        scaler.step(optimizer)
        scaler.update()
    else:
        loss.backward()
        optimizer.step()


__all__ = ["autocast_context", "grad_scaler", "optimizer_step"]
