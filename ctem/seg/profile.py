"""Model profiling: parameters, complexity in the paper's convention and in torch's, and inference speed.

* Complexity "GMac" follows ptflops with functional counting off (the convention that reproduces the
  reference paper's FLOPs column): one multiply-add per conv/linear MAC plus bias adds, one op per element for
  BatchNorm, activations, pooling and ``nn.Upsample``; functional calls (``F.interpolate``, ``F.pad``, ``+``)
  are not counted. (ptflops >= 0.7 also counts functionals by default, which double-counts ``nn.PReLU``
  through ``F.prelu`` and adds the final ``F.interpolate``: about 0.9 % more for DABNet.)
* "torch GFLOPs" is ``torch.utils.flop_counter.FlopCounterMode``: two FLOPs per multiply-add, convolutions
  and matrix products only. Report it labelled as such; it is about twice the GMac figure.
* Speed: batch 1, eval mode, ``no_grad``, a random input of the stated size already on the device (no
  preprocessing timed), warm-up forwards excluded, the median over repeats; on CUDA each forward is
  bracketed by ``torch.cuda.synchronize()``. :func:`profile_in_fresh_process` runs a model in a new Python
  process so that one model's allocator and thread-pool state does not colour the next one's timing.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import torch
import torch.nn as nn

from ctem.errors import CtemError
from ctem.seg.config import PROFILE_SIZE
from ctem.seg.models import build, names
from ctem.stage import ParamError


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def complexity_gmac(model: nn.Module, height: int, width: int) -> float:
    """Complexity in GMac (ptflops convention, functionals not counted) for one 3xHxW input, batch 1."""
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
                backend_specific_config={"count_functional": False},
            )
    finally:
        model.train(was_training)
    if macs is None:
        raise CtemError(f"ptflops could not count {type(model).__name__} at {height}x{width}")
    return float(macs) / 1e9


def torch_gflops(model: nn.Module, height: int, width: int) -> float:
    """Torch's ``FlopCounterMode`` count (2 FLOPs per multiply-add) in GFLOPs for one 3xHxW input, batch 1."""
    from torch.utils.flop_counter import FlopCounterMode

    was_training = model.training
    model.eval()
    device = _model_device(model)
    try:
        x = torch.zeros(1, 3, height, width, device=device)
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            model(x)
    finally:
        model.train(was_training)
    return float(counter.get_total_flops()) / 1e9


def _model_device(model: nn.Module) -> torch.device:
    try:
        return next(model.parameters()).device
    except StopIteration:
        return torch.device("cpu")


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"`` or ``"cuda:N"`` as a torch device; CUDA asked for but absent is a
    :class:`ctem.stage.ParamError` of parameter ``device``."""
    if device == "cpu":
        return torch.device("cpu")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ParamError("device", f"{device}: CUDA is not available on this machine (torch {torch.__version__})")
        dev = torch.device(device)
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ParamError("device", f"{device}: only {torch.cuda.device_count()} CUDA device(s) present")
        return dev
    raise ParamError("device", f"must be cpu or cuda (or cuda:N), got {device!r}")


def measure_latency(
    model: nn.Module,
    height: int,
    width: int,
    device: str = "cpu",
    warmup: int = 3,
    repeats: int = 10,
) -> dict[str, Any]:
    """Time batch-1 forwards of ``model`` on a 1x3xHxW input.

    Returns ``{"device", "median_ms", "min_ms", "max_ms", "fps" (1000 / median), "warmup", "repeats"}``.
    """
    if repeats < 1:
        raise CtemError(f"repeats must be at least 1, got {repeats}")
    dev = resolve_device(device)
    model = model.to(dev).eval()
    x = torch.randn(1, 3, height, width, generator=torch.Generator().manual_seed(0)).to(dev)
    cuda = dev.type == "cuda"

    def sync() -> None:
        if cuda:
            torch.cuda.synchronize(dev)

    times: list[float] = []
    with torch.no_grad():
        for _ in range(max(0, warmup)):
            model(x)
        sync()
        for _ in range(repeats):
            sync()
            t0 = time.perf_counter()
            model(x)
            sync()
            times.append((time.perf_counter() - t0) * 1e3)
    med = statistics.median(times)
    return {
        "device": str(dev),
        "median_ms": med,
        "min_ms": min(times),
        "max_ms": max(times),
        "fps": 1e3 / med,
        "warmup": warmup,
        "repeats": repeats,
    }


def profile_model(
    name: str,
    num_classes: int,
    height: int = PROFILE_SIZE[0],
    width: int = PROFILE_SIZE[1],
    options: dict[str, Any] | None = None,
    devices: tuple[str, ...] = ("cpu",),
    warmup: int = 3,
    repeats: int = 10,
    threads: int | None = None,
) -> dict[str, Any]:
    """Profile registered model ``name`` in this process.

    Returns ``{"name", "options", "size": [H, W], "params", "gmac", "torch_gflops", "threads",
    "latency": {device: measure_latency(...)}}``. The counts are taken on CPU.
    """
    old_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        torch.manual_seed(0)
        model = build(name, num_classes, **(options or {}))
        out: dict[str, Any] = {
            "name": name,
            "options": options or {},
            "size": [height, width],
            "params": count_parameters(model),
            "gmac": complexity_gmac(model, height, width),
            "torch_gflops": torch_gflops(model, height, width),
            "threads": torch.get_num_threads(),
            "latency": {},
        }
        for device in devices:
            out["latency"][device] = measure_latency(model, height, width, device, warmup, repeats)
            model = model.cpu()
    finally:
        torch.set_num_threads(old_threads)
    return out


def profile_in_fresh_process(
    name: str,
    num_classes: int,
    height: int = PROFILE_SIZE[0],
    width: int = PROFILE_SIZE[1],
    options: dict[str, Any] | None = None,
    devices: tuple[str, ...] = ("cpu",),
    warmup: int = 3,
    repeats: int = 10,
    threads: int | None = 2,
    timeout: float = 1800.0,
) -> dict[str, Any]:
    """:func:`profile_model` run in a new Python process (same interpreter); returns its result."""
    for device in devices:
        resolve_device(device)  # a clear error here rather than a traceback from the child
    spec = {
        "name": name,
        "num_classes": num_classes,
        "height": height,
        "width": width,
        "options": options or {},
        "devices": list(devices),
        "warmup": warmup,
        "repeats": repeats,
        "threads": threads,
    }
    code = "import sys; from ctem.seg.profile import _child_main; sys.exit(_child_main(sys.argv[1]))"
    env = dict(os.environ)
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code, json.dumps(spec)],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
        )
    except subprocess.TimeoutExpired:
        raise CtemError(f"profiling model {name!r} took longer than {timeout:.0f} s") from None
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        raise CtemError(f"profiling model {name!r} at {height}x{width} failed: {' | '.join(tail)}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise CtemError(f"profiling model {name!r}: the profiling process printed no result")
    return json.loads(lines[-1])


def _child_main(spec_json: str) -> int:
    """Entry point of the fresh profiling process: print profile_model's result as one JSON line."""
    spec = json.loads(spec_json)
    opts = {k: (tuple(v) if isinstance(v, list) else v) for k, v in spec["options"].items()}
    result = profile_model(
        spec["name"],
        spec["num_classes"],
        spec["height"],
        spec["width"],
        opts,
        tuple(spec["devices"]),
        spec["warmup"],
        spec["repeats"],
        spec["threads"],
    )
    print(json.dumps(result))
    return 0


def model_summaries(height: int = PROFILE_SIZE[0], width: int = PROFILE_SIZE[1],
                    num_classes: int = 6) -> list[dict[str, Any]]:
    """``[{"name", "params", "gmac", "torch_gflops"}]`` for every registered model at 3xHxW (no timing)."""
    if height < 1 or width < 1:
        raise ParamError("size", f"must be positive, got {height}x{width}")
    rows = []
    for name in names():
        model = build(name, num_classes)
        rows.append(
            {
                "name": name,
                "params": count_parameters(model),
                "gmac": complexity_gmac(model, height, width),
                "torch_gflops": torch_gflops(model, height, width),
            }
        )
    return rows
