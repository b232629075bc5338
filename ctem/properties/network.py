"""Per-pixel class probabilities from a segmentation checkpoint (``ctem train``'s ``checkpoint.pt``).

The image is resized to the checkpoint's training size, normalised as in training, and the logits are
resized back to the image's own size (bilinear) before the softmax over classes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ctem.compute import available_cpus
from ctem.errors import CtemError
from ctem.io.classes import ClassMap


def load_network(checkpoint: Path | str, classes: ClassMap, device: str = "cpu", threads: int | None = None):
    """(model in eval mode, checkpoint dict); a checkpoint trained for another class map is a CtemError.

    ``threads``: torch CPU threads (None: the current setting), at most the cores this process may use.
    """
    import torch

    from ctem.seg.train import load_checkpoint  # torch: only a prediction from a network needs it

    wanted = int(threads if threads is not None else torch.get_num_threads())
    torch.set_num_threads(max(1, min(wanted, available_cpus())))
    model, ckpt = load_checkpoint(checkpoint, device)
    names = list(ckpt.get("class_names") or [])
    if names != classes.names or int(ckpt.get("num_classes", -1)) != classes.num_classes:
        raise CtemError(
            f"{checkpoint}: the network was trained for classes {names} but the data have {classes.names} "
            f"(a checkpoint for another class map)"
        )
    if sorted(classes.ids) != list(range(classes.num_classes)):
        raise CtemError(f"class map: ids must be 0..K-1 to match the network's outputs, got {classes.ids}")
    return model, ckpt


def class_probabilities(model, image: np.ndarray, size: tuple[int, int] | None = None, device: str = "cpu"):
    """(H, W, 3) uint8 RGB -> (H, W, K) float32 class probabilities (softmax), at the image's size.

    ``size`` (h, w): the network's input size (the checkpoint's training size); None = the image's own.
    """
    import torch
    import torch.nn.functional as F

    from ctem.seg.augment import normalize, resize_image  # torch, as above

    H, W = image.shape[:2]
    h, w = (H, W) if size is None else (int(size[0]), int(size[1]))
    x = torch.from_numpy(normalize(resize_image(image, h, w)))[None].to(device)
    with torch.no_grad():
        logits = model(x)
        if logits.shape[-2:] != (H, W):
            logits = F.interpolate(logits, size=(H, W), mode="bilinear", align_corners=False)
        prob = torch.softmax(logits.float(), dim=1)[0]
    return np.ascontiguousarray(prob.permute(1, 2, 0).cpu().numpy())
