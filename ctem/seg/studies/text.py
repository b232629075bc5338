"""How the results document writes numbers: percentages and minutes."""

from __future__ import annotations

from ctem.seg.benchmark_table import fmt


def pct(v: float | None, digits: int = 1) -> str:
    """A fraction as a percentage with ``digits`` decimals; ``-`` for None or NaN."""
    return fmt(v, 100, digits)


def minutes(seconds: float | None) -> str:
    """Minutes, with two decimals under one minute."""
    if seconds is None:
        return "-"
    return f"{seconds / 60:.1f}" if seconds >= 60 else f"{seconds / 60:.2f}"


__all__ = ["minutes", "pct"]
