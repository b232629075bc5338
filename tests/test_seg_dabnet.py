"""DABNet / DABNet-Lite: exact parameter counts, the paper's complexity, any input size, registry, profiling."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn

from ctem.errors import CtemError
from ctem.seg.models import build, names
from ctem.seg.models.dabnet import DABModule
from ctem.seg.profile import complexity_gmac, count_parameters, measure_latency, profile_model, torch_gflops

torch.set_num_threads(1)

# NOTES section 2 / the paper's Tables IV and V, at 6 classes and 1x3x540x960
REFERENCE = [
    ("dabnet", {}, 753_276, 10.357),
    ("dabnet", {"modules": (2, 4)}, 563_196, 8.281),
    ("dabnet-lite", {}, 394_748, 6.907),
]


def test_registry_names_and_unknown_model():
    assert {"dabnet", "dabnet-lite"} <= set(names())
    with pytest.raises(CtemError, match="unknown model 'dabnet-xl'.*dabnet-lite"):
        build("dabnet-xl", 6)


@pytest.mark.parametrize("name,options,params,_gmac", REFERENCE)
def test_exact_parameter_counts(name, options, params, _gmac):
    assert count_parameters(build(name, 6, **options)) == params


def test_parameter_formula_of_the_notes():
    # a DAB module has 5C^2 + 18C parameters; the whole net 751,722 + 259 x classes for (3, 6)
    for c in (64, 128):
        assert count_parameters(DABModule(c, d=2)) == 5 * c * c + 18 * c
    for k in (2, 6, 19):
        assert count_parameters(build("dabnet", k)) == 751_722 + 259 * k
    # the Lite is the same builder with (2, 2); modules=(2, 2) on "dabnet" gives the same count
    assert count_parameters(build("dabnet", 6, modules=(2, 2))) == 394_748
    assert build("dabnet-lite", 6).dilations2 == (4, 4)
    assert build("dabnet", 6).dilations2 == (4, 4, 8, 8, 16, 16)


@pytest.mark.parametrize("name,options,_params,gmac", REFERENCE)
def test_complexity_within_one_percent_of_the_paper(name, options, _params, gmac):
    got = complexity_gmac(build(name, 6, **options), 540, 960)
    assert got == pytest.approx(gmac, rel=0.01)


@pytest.mark.parametrize("size", [(540, 960), (33, 47), (31, 64), (1, 1), (17, 5)])
def test_output_size_equals_input_size(size):
    model = build("dabnet-lite", 6).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 3, *size))
    assert out.shape == (1, 6, *size)
    assert torch.isfinite(out).all()


def test_padding_is_bottom_right_zeros_and_logits_are_cropped():
    model = build("dabnet-lite", 3).eval()
    x = torch.randn(2, 3, 32, 48)
    odd = x[..., :29, :45]
    with torch.no_grad():
        assert torch.equal(model(x), model.forward_padded(x))  # aligned: no padding at all
        padded = torch.nn.functional.pad(odd, (0, 3, 0, 3))
        expected = model.forward_padded(padded)[..., :29, :45]
        assert torch.allclose(model(odd), expected)


def test_bad_module_options_are_clear_errors():
    with pytest.raises(CtemError, match="explicit dilations2"):
        build("dabnet", 6, modules=(3, 7))
    with pytest.raises(CtemError, match="pair"):
        build("dabnet", 6, modules=3)
    m = build("dabnet", 6, modules=(1, 7), dilations2=(2, 2, 4, 4, 8, 8, 16))
    assert len(m.DAB_Block_2) == 7


def test_torch_flop_count_of_a_single_convolution():
    # independent count: FlopCounterMode counts 2 FLOPs per multiply-add; ptflops one MAC (+ nothing for bias=False)
    conv = nn.Conv2d(3, 8, 3, padding=1, bias=False)
    h, w = 20, 30
    macs = 3 * 8 * 9 * h * w
    assert torch_gflops(conv, h, w) * 1e9 == pytest.approx(2 * macs)
    assert complexity_gmac(conv, h, w) * 1e9 == pytest.approx(macs)


def test_latency_and_in_process_profile():
    # (the fresh-process path is exercised by the benchmark-models CLI test)
    lat = measure_latency(build("dabnet-lite", 6), 32, 48, "cpu", warmup=1, repeats=3)
    assert lat["min_ms"] <= lat["median_ms"] <= lat["max_ms"]
    assert lat["fps"] == pytest.approx(1000.0 / lat["median_ms"])
    threads = torch.get_num_threads()
    prof = profile_model("dabnet", 6, 64, 96, {"modules": (2, 4)}, ("cpu",), 1, 2, threads=2)
    assert torch.get_num_threads() == threads  # restored
    assert prof["params"] == 563_196
    assert prof["gmac"] == pytest.approx(complexity_gmac(build("dabnet", 6, modules=(2, 4)), 64, 96))
    assert prof["latency"]["cpu"]["repeats"] == 2 and prof["threads"] == 2


def test_cuda_absent_is_a_clear_error():
    if torch.cuda.is_available():
        pytest.skip("CUDA is present")
    with pytest.raises(CtemError, match="CUDA is not available"):
        measure_latency(build("dabnet-lite", 6), 32, 32, "cuda")
