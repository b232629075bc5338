"""The fewest key frames, exactly, for propagation that fuses the nearest key before and the nearest after.

With ``max_keys`` = 2 (the default) a frame between two consecutive keys a < t < b is labelled from a and b
(those within the window), a frame before the first key from the first two and one after the last from the
last two. Whether a plan gives every frame its coverage goal therefore only depends on consecutive keys, and
the fewest keys is a shortest path through pairs of consecutive keys (dynamic programming, ties broken by the
higher least coverage). Coverages are those of :class:`ctem.labels.keyframes.VisibilityModel`. A frame
beyond the window of the key before it is scored from the key after it alone, though propagation would add
the next key after that when it lies within the window: the plan may then be a little cautious, never short.
With ``max_keys`` > 2 the path is scored with two keys per frame, fewer than propagation fuses: the plan still
reaches the goal, but may not be the fewest.

Cost: every pair of frames at most ``2 window + 1`` apart, with the frames between them (frames x window^2
coverage evaluations at most; a pair stops at its first frame below the goal).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol


class CoverageModel(Protocol):
    """What a plan is scored with (:class:`ctem.labels.keyframes.VisibilityModel` is one)."""

    num_frames: int
    window: int

    def coverage(self, t: int, keys: Sequence[int]) -> float:
        """Predicted coverage of frame t when ``keys`` (sorted) are annotated."""


def _span_min(model: CoverageModel, keys: Sequence[int], frames: range, goal: float) -> float | None:
    """Least coverage of ``frames`` from ``keys`` (None as soon as one is below ``goal``)."""
    least = 1.0
    for t in frames:
        c = model.coverage(t, list(keys))
        if c < goal:
            return None
        least = min(least, c)
    return least


def plan_pairs(model: CoverageModel, goal: float) -> list[int]:
    """The fewest keys giving every frame at least ``goal`` coverage, with each frame scored from the nearest
    key before and after it (see the module's docstring); among those, the highest least coverage."""
    n, span = model.num_frames, 2 * model.window + 1
    best: tuple[tuple[int, float], list[int]] | None = None
    for k in range(n):  # one key for the whole trial
        head = _span_min(model, [k], range(k), goal)
        tail = _span_min(model, [k], range(k + 1, n), goal) if head is not None else None
        if tail is not None and (best is None or (1, -min(head, tail)) < best[0]):
            best = ((1, -min(head, tail)), [k])
    # state (a, b): a and b are the last two keys; value (keys so far, -least coverage so far), previous key
    states: dict[tuple[int, int], tuple[tuple[int, float], int | None]] = {}
    ending: dict[int, list[int]] = {}  # b -> the a of every state (a, b)
    for b in range(1, n):
        for a in range(max(0, b - span), b):
            between = _span_min(model, [a, b], range(a + 1, b), goal)
            if between is None:
                continue
            options = []
            head = _span_min(model, [a, b], range(a), goal)  # a is the first key
            if head is not None:
                options.append(((2, -min(head, between)), None))
            for x in ending.get(a, ()):
                (count, neg), _ = states[(x, a)]
                options.append(((count + 1, -min(-neg, between)), x))
            if options:
                states[(a, b)] = min(options, key=lambda o: o[0])
                ending.setdefault(b, []).append(a)
    for (a, b), ((count, neg), _) in states.items():
        if n - 1 - b > model.window:  # the last frame would have no key within the window
            continue
        tail = _span_min(model, [a, b], range(b + 1, n), goal)
        if tail is None:
            continue
        value = (count, -min(-neg, tail))
        if best is None or value < best[0]:
            keys, state = [a, b], (a, b)
            while (prev := states[state][1]) is not None:
                keys.insert(0, prev)
                state = (prev, state[0])
            best = (value, keys)
    return best[1] if best is not None else list(range(n))


__all__ = ["CoverageModel", "plan_pairs"]
