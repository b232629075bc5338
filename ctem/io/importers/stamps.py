"""Time stamps: parsing them from file names and associating two streams by nearest stamp."""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np

from ctem.errors import CtemError

UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_NUMBER = re.compile(r"\d+(?:\.\d+)?")
MAX_STAMP_DIGITS = 40
"""Most digits of a time stamp in a file name (nanoseconds since 1970 have 19)."""


def stamp_from_name(stem: str, unit: str = "s", where: str = "") -> float:
    """The last number in a file stem, in seconds (``unit``: s, ms, us or ns): ``1305031102.175304`` ->
    1305031102.175304, ``depth_1690000000123456789`` with unit ns -> 1690000000.123456789."""
    if unit not in UNITS:
        raise CtemError(f"unknown stamp unit {unit!r} (one of {', '.join(UNITS)})")
    found = _NUMBER.findall(stem)
    if not found:
        raise CtemError(f"{where or stem}: no time stamp in the file name {stem!r}")
    text = found[-1]
    if len(text) > MAX_STAMP_DIGITS:  # float() would read 400 digits as inf, int() refuses 4300
        raise CtemError(f"{where or stem}: the time stamp in the file name has {len(text)} digits (at most "
                        f"{MAX_STAMP_DIGITS})")
    if unit == "ns" and "." not in text:  # keep nanosecond integers exact before the division
        return int(text) // 1_000_000_000 + (int(text) % 1_000_000_000) * 1e-9
    return float(text) * UNITS[unit]


def frame_from_name(stem: str, where: str = "") -> int:
    """The last whole number in a file stem, as a frame index: ``00287_color`` -> 287."""
    found = re.findall(r"\d+", stem)
    if not found:
        raise CtemError(f"{where or stem}: no frame number in the file name {stem!r}")
    return int(found[-1])


def associate(a: np.ndarray, b: np.ndarray, max_dt: float) -> np.ndarray:
    """One-to-one association of stamps ``a`` (n,) with stamps ``b`` (m,) by nearest stamp.

    Candidate pairs within ``max_dt`` seconds are taken greedily in order of increasing difference (the
    TUM RGB-D ``associate.py`` rule), each stamp at most once. Returns (n,) indices into ``b``, -1 where
    ``a[i]`` has no partner.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    out = np.full(len(a), -1, int)
    if len(a) == 0 or len(b) == 0:
        return out
    order = np.argsort(b)
    bs = b[order]
    cand_i, cand_j, cand_d = [], [], []
    lo = np.searchsorted(bs, a - max_dt, side="left")
    hi = np.searchsorted(bs, a + max_dt, side="right")
    for i in range(len(a)):
        for k in range(lo[i], hi[i]):
            cand_i.append(i)
            cand_j.append(order[k])
            cand_d.append(abs(a[i] - bs[k]))
    used_b = np.zeros(len(b), bool)
    for k in np.argsort(np.asarray(cand_d), kind="stable"):
        i, j = cand_i[k], cand_j[k]
        if out[i] < 0 and not used_b[j]:
            out[i] = j
            used_b[j] = True
    return out


def pair_colour_depth(
    c_st: np.ndarray,
    d_st: np.ndarray,
    max_dt: float,
    skip_unmatched: bool,
    colour_name: Callable[[int], str],
    depth_name: Callable[[int], str],
    unmatched: Callable[[int, int], str],
) -> tuple[np.ndarray, np.ndarray, list[tuple[str, str]], list[dict[str, str]]]:
    """Pair colour frames with depth frames by nearest stamp (:func:`associate`), in colour-stamp order.

    A colour frame without a depth partner is a CtemError, ``unmatched(i, count)`` naming the first one
    (``i``) and the count, unless ``skip_unmatched``: then it is left out and listed in ``dropped``.
    Returns (kept colour indices (k,), the association (n,) into the depth frames, (colour, depth) names of
    the kept pairs, dropped frames as ``{"name", "reason"}``).
    """
    match = associate(c_st, d_st, max_dt)
    missing = np.flatnonzero(match < 0)
    dropped: list[dict[str, str]] = []
    if len(missing):
        if not skip_unmatched:
            raise CtemError(f"{unmatched(int(missing[0]), len(missing))}; set skip_unmatched to leave them out")
        dropped = [{"name": colour_name(int(k)), "reason": f"no depth within {max_dt} s"} for k in missing]
    keep = np.flatnonzero(match >= 0)
    keep = keep[np.argsort(np.asarray(c_st)[keep], kind="stable")]
    names = [(colour_name(int(i)), depth_name(int(match[i]))) for i in keep]
    return keep, match, names, dropped
