"""Model profiling: parameters and complexity in the paper's convention.

Complexity "GMac" follows ptflops (the convention that reproduces the reference paper's FLOPs column): one
multiply-add per conv/linear MAC plus bias adds, one op per element for BatchNorm, activations, pooling and
``nn.Upsample``; functional ``F.interpolate`` is not counted.
"""

from __future__ import annotations

import torch
import torch.nn as nn


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def complexity_gmac(model: nn.Module, height: int, width: int) -> float:
    """Complexity in GMac (ptflops convention) for one 3xHxW input, batch 1."""
    from ptflops import get_model_complexity_info

    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            macs, _ = get_model_complexity_info(
                model,
                (3, height, width),
                as_strings=False,
                print_per_layer_stat=False,
                verbose=False,
                backend="pytorch",
                # Module hooks only: ptflops >= 0.7.3 also patches torch.nn.functional by default, which counts
                # nn.ReLU / nn.MaxPool2d / nn.Upsample twice (module hook + the F.* call inside) and F.interpolate.
                backend_specific_config={"count_functional": False},
            )
    finally:
        model.train(was_training)
    return float(macs) / 1e9
