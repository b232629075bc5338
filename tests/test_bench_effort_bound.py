"""tools/bench_effort_bound.py: its lower bound never exceeds the fewest keys (found here by trying every set),
is exact where the answer is plain, and its true visibility is that of the yard's geometry."""

import importlib.util
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

from ctem.labels.keyframes import VisibilityModel

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_keyplan import random_model  # noqa: E402


def _tool():
    spec = importlib.util.spec_from_file_location("bench_effort_bound", ROOT / "tools" / "bench_effort_bound.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def fewest_any_fusion(model: VisibilityModel, goal: float) -> int:
    """Fewest keys when a frame may fuse every key within the window (what the bound relaxes to)."""
    n, win = model.num_frames, model.window

    def coverage(t, keys):
        if t in keys:
            return 1.0
        acc = np.zeros_like(model.bits[(t, t + 1 if t + 1 < n else t - 1)])
        for k in keys:
            if abs(k - t) <= win:
                acc = acc | model.bits[(t, k)]
        return int(np.bitwise_count(acc).sum()) / int(model.valid[t])

    for size in range(1, n + 1):
        for keys in itertools.combinations(range(n), size):
            if all(coverage(t, set(keys)) >= goal for t in range(n)):
                return size
    raise AssertionError("unreachable")


@pytest.mark.parametrize("seed", range(4))
def test_the_bound_is_at_most_the_fewest_keys(seed):
    tool = _tool()
    model = random_model(9, 3, seed)
    bound = tool.lower_bound(model, 0.9)
    best = fewest_any_fusion(model, 0.9)
    assert bound <= best + 1e-6
    assert bound >= 0.5 * best  # and not vacuous


def test_the_bound_where_the_answer_is_plain():
    tool = _tool()
    n, s = 8, 16
    blind = {(t, k): np.packbits(np.zeros(s, bool)) for t in range(n) for k in range(n) if k != t}
    # the relaxation's optimum is fractional: 0.95 of a key covers 0.95 of a frame
    # frames that see nothing of each other: each must be a key (0.95 each in the relaxation)
    assert tool.lower_bound(VisibilityModel(n, n, 2, np.full(n, s), blind), 0.95) == pytest.approx(0.95 * n)
    # frames that see all of each other: one key
    seeing = {p: np.packbits(np.ones(s, bool)) for p in blind}
    assert tool.lower_bound(VisibilityModel(n, n, 2, np.full(n, s), seeing), 0.95) == pytest.approx(0.95)
    # within a window of 2: frames 0-2 and 5-7 share no key, so two keys
    near = VisibilityModel(n, 2, 2, np.full(n, s), {p: b for p, b in seeing.items() if abs(p[0] - p[1]) <= 2})
    assert tool.lower_bound(near, 0.95) == pytest.approx(2 * 0.95)


def test_true_visibility_sees_the_same_ground_from_nearby_frames():
    tool = _tool()
    model = tool.true_visibility(0, 0, 6, 54, 96, 8)
    assert model.valid.min() > 0.9 * (54 // 8 + 1) * (96 // 8)  # the hall closes the view: every sample hits
    cov = [int(np.bitwise_count(model.bits[(t, t + 1)]).sum()) / model.valid[t] for t in range(5)]
    assert min(cov) > 0.8  # the next frame, a fifth of a second on, sees most of what this one sees
    far = tool.within(model, 1)
    assert set(far.bits) == {p for p in model.bits if abs(p[0] - p[1]) <= 1}
