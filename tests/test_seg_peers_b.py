"""Peer networks of the paper's Table V, second half: ContextNet, Fast-SCNN, CGNet, ESPNetV2.

Parameter counts and complexity are checked against the figures measured on the public reference
implementations (../shared/reference/NOTES.md, section 2), at 6 classes and a 540x960 input.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from seg_fixtures import peer_gmac, peer_model

from ctem.seg.models import build, names
from ctem.seg.models.padding import pad_to_multiple
from ctem.seg.profile import count_parameters

NUM_CLASSES = 6
# name: (reference parameters, reference GMac, height at which the GMac were measured; width 960)
REFERENCE = {
    "contextnet": (874_886, 1.754, 540),
    "fast-scnn": (1_136_374, 1.737, 540),
    "cgnet": (492_978, 6.924, 540),
    "espnetv2": (1_246_402, 5.64, 544),
}
MODELS = list(REFERENCE)


def _model(name: str) -> nn.Module:
    return peer_model(name, NUM_CLASSES)


def _gmac(name: str, height: int, width: int = 960) -> float:
    return peer_gmac(name, NUM_CLASSES, height, width)


def test_registered():
    assert set(MODELS) <= set(names())


@pytest.mark.parametrize("name", MODELS)
def test_parameter_count_matches_reference(name):
    expected = REFERENCE[name][0]
    assert count_parameters(_model(name)) == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("name", MODELS)
def test_complexity_matches_reference(name):
    _, expected, height = REFERENCE[name]
    assert _gmac(name, height) == pytest.approx(expected, rel=0.03)


def test_espnetv2_is_counted_at_its_padded_size():
    # 540 rows are padded to 544 before the network runs, so both sizes cost the same
    assert _gmac("espnetv2", 540) == pytest.approx(_gmac("espnetv2", 544), rel=1e-9)


@pytest.mark.parametrize(
    ("name", "per_class"),
    [("contextnet", 128 + 1), ("fast-scnn", 128 + 1), ("cgnet", 256)],
)
def test_classifier_grows_with_the_class_count(name, per_class):
    # the only class-dependent layer is the last 1x1 convolution (with bias for ContextNet and Fast-SCNN)
    more = 13
    assert count_parameters(build(name, NUM_CLASSES + more)) - count_parameters(build(name, NUM_CLASSES)) == (
        more * per_class)


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("size", [(540, 960), (544, 960), (97, 131)])
def test_output_matches_input_size(name, size):
    x = torch.rand(1, 3, *size)
    with torch.no_grad():
        y = _model(name)(x)
    assert y.shape == (1, NUM_CLASSES, *size)
    assert torch.isfinite(y).all()


def test_espnetv2_pads_and_crops():
    # logits at 540x960 are the top rows of the logits of the image zero-padded to 544x960
    model = _model("espnetv2")
    x = torch.rand(1, 3, 540, 960)
    with torch.no_grad():
        y = model(x)
        y_padded = model(pad_to_multiple(x, 16))
    assert y_padded.shape[-2:] == (544, 960)
    torch.testing.assert_close(y, y_padded[..., :540, :], rtol=1e-5, atol=1e-5)


def _fixed_batch() -> tuple[torch.Tensor, torch.Tensor]:
    """Two 64x96 images of coloured class blocks (16x16) with noise, and their labels (some ignored)."""
    g = torch.Generator().manual_seed(1)
    blocks = torch.randint(0, NUM_CLASSES, (2, 4, 6), generator=g)
    labels = blocks.repeat_interleave(16, dim=1).repeat_interleave(16, dim=2)
    colours = torch.rand(NUM_CLASSES, 3, generator=g)
    images = colours[labels].permute(0, 3, 1, 2) + 0.1 * torch.randn(2, 3, 64, 96, generator=g)
    labels = labels.clone()
    labels[:, :4, :] = 255
    return images, labels


@pytest.mark.parametrize("name", MODELS)
def test_one_training_step_lowers_the_loss(name):
    torch.manual_seed(0)
    model = build(name, NUM_CLASSES).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    images, labels = _fixed_batch()

    def loss() -> torch.Tensor:
        torch.manual_seed(7)  # the same dropout masks before and after the step
        return F.cross_entropy(model(images), labels, ignore_index=255)

    before = loss()
    optimizer.zero_grad()
    before.backward()
    optimizer.step()
    with torch.no_grad():
        after = loss()
    assert torch.isfinite(before)
    assert after.item() < before.item()
