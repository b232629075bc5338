"""Label propagation on real RGB-D (7-Scenes redkitchen, frames 150-179, ../shared/data): ctem beside DIS optical
flow and no warp, by distance to the key.

The "annotation": six k-means colour clusters (Lab) of frame 0; each later frame is compared with its own
quantisation by the same codebook (agreement on the labelled pixels; coverage = labelled share of all pixels).
One key (frame 0) per target, window 30. Rows: ctem as before this change (``--pose-smoothing 0``, no residual
alignment, no fill), ctem's default (pose smoothing auto, residual alignment, ``fill="flow"``), ctem's default
without residual alignment, DIS flow (preset medium, target to key in one hop, nearest-neighbour label warp;
coverage = pixels landing inside the key image) and no warp. Also the pose smoothing that ``auto`` chose and
the poses' distance from plain interpolation.

    python tools/bench_propagation_real.py [--data ../shared/data/7scenes-redkitchen]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from ctem.console import set_quiet

DISTANCES = (5, 10, 20, 29)
BEFORE = "ctem before issue 16 (--pose-smoothing 0, no residual, no fill, mixed kept)"
DEFAULT = "ctem default (pose smoothing auto, residual alignment, fill flow, mixed rejected)"
FLOW = "DIS flow (medium, target to key, one hop)"
ROOT = Path(__file__).resolve().parents[1]


def flow_label(key_color: np.ndarray, color: np.ndarray, key_label: np.ndarray) -> np.ndarray:
    """DIS flow (medium) from the target to the key, one hop; the key's label at the nearest key pixel."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    f = dis.calc(cv2.cvtColor(color, cv2.COLOR_RGB2GRAY), cv2.cvtColor(key_color, cv2.COLOR_RGB2GRAY), None)
    H, W = key_label.shape
    gx, gy = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    mx, my = gx + f[..., 0], gy + f[..., 1]
    inside = (mx >= -0.5) & (mx < W - 0.5) & (my >= -0.5) & (my < H - 0.5)
    ui = np.where(inside, np.floor(mx + 0.5), 0).astype(np.int64)
    vi = np.where(inside, np.floor(my + 0.5), 0).astype(np.int64)
    return np.where(inside, key_label[vi, ui], 255).astype(np.uint8)


def _in_key_view(depth: np.ndarray, T_world_key: np.ndarray, T_world_target: np.ndarray, camera) -> np.ndarray:
    """(H, W) bool: target pixels whose point (depth holes filled) projects into the key image, in front of it."""
    from ctem.labels.propagation.residual import fill_depth
    from ctem.labels.propagation.warp import key_coordinates

    _, x, y = key_coordinates(fill_depth(depth), camera, np.linalg.inv(T_world_key) @ T_world_target)
    H, W = depth.shape
    with np.errstate(invalid="ignore"):
        return (x >= -0.5) & (x < W - 0.5) & (y >= -0.5) & (y < H - 0.5)


def _pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    c = np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]) * 1000.0), float(np.degrees(np.arccos(c)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "7scenes-redkitchen")
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(f"real data not available: {args.data} is absent")
        return 1
    set_quiet(True)
    from ctem.io.importers import import_rgbd
    from ctem.io.importers.params import ImportRgbdParams
    from ctem.io.recording import Recording
    from ctem.labels.colour_clusters import colour_codebook, quantise_colours
    from ctem.labels.poses import choose_half_window, smoothed_camera_poses
    from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame

    work = Path(tempfile.mkdtemp(prefix="bench_propagation_real_"))
    try:
        out = import_rgbd(args.data, work / "coll", "redkitchen", params=ImportRgbdParams(format="7scenes")).path
        with Recording(out / "recording.h5") as rec:
            chosen, cv = choose_half_window(rec)
            plain = rec.camera_poses()
            auto = smoothed_camera_poses(rec, half_window=chosen)
            err = np.array([_pose_error(a, b) for a, b in zip(auto, plain, strict=True)])
            print(f"pose smoothing auto: chose {chosen:g} s (leave-one-out RMS error, mm, by half-window: "
                  f"{', '.join(f'{h}: {e:.3f}' for h, e in cv.items())}); poses vs plain interpolation: max "
                  f"{err[:, 0].max():.3f} mm, {err[:, 1].max():.4f} deg")
            fixed = smoothed_camera_poses(rec, half_window=0.2)
            err2 = np.array([_pose_error(a, b) for a, b in zip(fixed, plain, strict=True)])
            print(f"(the former fixed 0.2 s: max {err2[:, 0].max():.2f} mm, {err2[:, 1].max():.3f} deg from "
                  f"interpolation)")
            colors = [rec.color(i) for i in range(rec.num_frames)]
            depths = [rec.depth(i) for i in range(rec.num_frames)]
            centres = colour_codebook(colors[0])
            key_label = quantise_colours(colors[0], centres)
            runs = {
                BEFORE: (plain, PropagationParams(window=30, max_keys=1, pose_smoothing=0.0, residual_align=False,
                                                  fill="none", reject_mixed=False), False),
                DEFAULT: (auto, PropagationParams(window=30, max_keys=1), True),
                "ctem default, --residual-resolution full":
                    (auto, PropagationParams(window=30, max_keys=1, residual_resolution="full"), True),
                "ctem default, --no-residual-align": (auto, PropagationParams(window=30, max_keys=1,
                                                                              residual_align=False), False),
            }
            rows: dict[str, dict[int, tuple[float, float]]] = {}
            secs: dict[str, float] = {}
            for name, (poses, params, with_color) in runs.items():
                key = KeyFrame.build(0, key_label, depths[0], poses[0], color=colors[0] if with_color else None,
                                     depth_tol=params.depth_tol if params.reject_mixed else None,
                                     fill_all=params.fill == "flow" and params.residual_align)
                rows[name] = {}
                t0 = time.perf_counter()
                for t in DISTANCES:
                    res = propagate_frame(depths[t], poses[t], t, [key], rec.camera, params,
                                          target_color=colors[t] if with_color else None)
                    own = quantise_colours(colors[t], centres)
                    m = res.label != 255
                    rows[name][t] = (float(np.mean(res.label[m] == own[m])), float(m.mean()))
                secs[name] = (time.perf_counter() - t0) / len(DISTANCES)
            rows[FLOW] = {}
            outside: dict[int, tuple[float, float, float]] = {}
            t0 = time.perf_counter()
            for t in DISTANCES:
                lab = flow_label(colors[0], colors[t], key_label)
                own = quantise_colours(colors[t], centres)
                m = lab != 255
                rows[FLOW][t] = (float(np.mean(lab[m] == own[m])),
                                                                        float(m.mean()))
                seen = _in_key_view(depths[t], auto[0], auto[t], rec.camera)
                off = m & ~seen
                outside[t] = (float(seen.mean()), float(off.mean()),
                              float(np.mean(lab[off] == own[off])) if off.any() else float("nan"))
            secs[FLOW] = (time.perf_counter() - t0) / len(DISTANCES)
            rows["no warp"] = {t: (float(np.mean(key_label == quantise_colours(colors[t], centres))), 1.0)
                               for t in DISTANCES}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("\nwhat flow's coverage counts: share of the frame inside the key's field of view (the geometry, holes "
          "filled), and the share flow labels outside it, with its agreement there")
    for t in DISTANCES:
        print(f"  {t:>2} frames: in the key's view {outside[t][0]:.2f}; flow labels {outside[t][1]:.2f} of the frame "
              f"outside it (agreement {outside[t][2]:.3f})")
    names = list(rows)
    print("\n7-Scenes redkitchen 150-179, key frame 0 (k-means colour clusters), agreement (coverage), "
          "--window 30 --max-keys 1")
    print("| frames from the key | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for t in DISTANCES:
        print(f"| {t} | " + " | ".join(f"{rows[n][t][0]:.3f} ({rows[n][t][1]:.2f})" for n in names) + " |")
    print("| s per frame | " + " | ".join(f"{secs[n]:.3f}" if n in secs else "-" for n in names) + " |")
    new, flow = rows[DEFAULT], rows[FLOW]
    print("\ntargets (ctem default agreement >= flow's, coverage >= flow's - 0.05, at 5, 10, 20 frames):")
    for t in (5, 10, 20):
        a_ok = new[t][0] >= flow[t][0]
        c_ok = new[t][1] >= flow[t][1] - 0.05
        print(f"  {t:>2} frames: agreement {new[t][0]:.3f} vs {flow[t][0]:.3f} -> {'met' if a_ok else 'MISSED'}"
              f" ({new[t][0] - flow[t][0]:+.3f}); coverage {new[t][1]:.2f} vs {flow[t][1]:.2f} - 0.05 -> "
              f"{'met' if c_ok else 'MISSED'} ({new[t][1] - flow[t][1] + 0.05:+.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
