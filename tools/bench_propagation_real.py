"""Label propagation on real RGB-D (7-Scenes redkitchen, frames 150-179, and DTTD v1 scene 002, frames 287-346,
../shared/data): ctem beside DIS optical flow and no warp, by distance to the key.

The "annotation": six k-means colour clusters (Lab) of frame 0; each later frame is compared with its own
quantisation by the same codebook (agreement on the labelled pixels; coverage = labelled share of all pixels).
One key (frame 0) per target, window 30. Rows: ctem as before this change (``--pose-smoothing 0``, no residual
alignment, no fill), ctem's default (pose smoothing auto, residual alignment, ``fill="flow"``), ctem's default
without residual alignment, DIS flow (preset medium, target to key in one hop, nearest-neighbour label warp;
coverage = pixels landing inside the key image) and no warp. Also the pose smoothing that ``auto`` chose and
the poses' distance from plain interpolation.

DTTD (an Azure Kinect tracked by OptiTrack, 1280x720, 23-60 % of each frame with depth): read directly by
:func:`load_dttd` (no import: one pose per frame, as the tracker wrote it), the same proxy with the key at frame
287 and targets 5, 10 and 20 frames later, ``--window 20 --max-keys 1``; coverage is of the whole frame, with
the coverage of the valid-depth pixels beside it.

For both, a second table gives the coverage of what the key saw: the labelled share of the target pixels whose
point (holes filled) projects into the key image, ctem beside flow. Flow labels every pixel whose flow lands in
the key image, including what lies outside the key's view (at 20 frames 0.13 of the 7-Scenes frame, at an
agreement of 0.52); ctem leaves those unlabelled.

    python tools/bench_propagation_real.py [--data ../shared/data/7scenes-redkitchen]
        [--dttd ../shared/data/dttd-scene002] [--skip-7scenes]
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

from ctem.allocator import keep_freed_memory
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


def load_dttd(root: Path, frames: list[int]) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], np.ndarray]:
    """DTTD frames as ctem needs them: (K (3, 3), colours (H, W, 3) RGB, depths (H, W) float32 m, poses (N, 4, 4)
    T_world_camera).

    ``synchronized_camera_poses.csv`` holds the tracked body's pose per frame (quaternion x, y, z, w and position
    in metres); the camera is ``T_world_body @ inv(extrinsic)``: of the eight ways to combine the pose and
    ``camera/extrinsic.txt``, this one brings the geometric warp closest to the images (median distance to DIS
    flow 6.9 / 18.9 / 31.2 px at 5 / 10 / 20 frames; ``T_world_body @ extrinsic`` 19.6 / 24.1 / 74.0, the others
    over 100). The images are used as stored: undistorting colour and depth with ``camera/distortion.txt``
    (OpenCV's rational model) made the warp's colour error worse (5 frames: 8.2 vs 7.5 grey levels), so the
    stored frames are taken to be consistent with K as they are."""
    import csv

    from scipy.spatial.transform import Rotation

    K = np.loadtxt(root / "camera" / "intrinsic.txt")
    E = np.loadtxt(root / "camera" / "extrinsic.txt")
    poses = {}
    with open(root / "synchronized_camera_poses.csv", newline="") as f:
        for row in csv.DictReader(f):
            T = np.eye(4)
            T[:3, :3] = Rotation.from_quat([float(row[f"camera_Rotation_{a}"]) for a in "XYZW"]).as_matrix()
            T[:3, 3] = [float(row[f"camera_Position_{a}"]) for a in "XYZ"]
            poses[int(row["Frame"])] = T @ np.linalg.inv(E)
    colors, depths = [], []
    for i in frames:
        colors.append(cv2.cvtColor(cv2.imread(str(root / "data" / f"{i:05d}_color.jpg")), cv2.COLOR_BGR2RGB))
        depths.append(cv2.imread(str(root / "data" / f"{i:05d}_depth.png"), cv2.IMREAD_UNCHANGED).astype(np.float32)
                      / np.float32(1000.0))
    return K, colors, depths, np.array([poses[i] for i in frames])


DTTD_KEY = 287
DTTD_DISTANCES = (5, 10, 20)


def dttd_rows(root: Path) -> tuple[dict[str, dict[int, tuple[float, float, float]]], dict[str, float],
                                   dict[str, dict[int, float]]]:
    """{method: {distance: (agreement, coverage of the frame, coverage of valid-depth pixels)}} on DTTD, the
    seconds per target frame, and {ctem default, flow, "view": {distance: coverage of the key's view}} ("view":
    the view's share of the frame)."""
    from ctem.geometry.camera import PinholeCamera
    from ctem.labels.colour_clusters import colour_codebook, quantise_colours
    from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame

    frames = [DTTD_KEY] + [DTTD_KEY + d for d in DTTD_DISTANCES]
    K, colors, depths, poses = load_dttd(root, frames)
    H, W = depths[0].shape
    camera = PinholeCamera(K, W, H)
    centres = colour_codebook(colors[0])
    key_label = quantise_colours(colors[0], centres)
    own = [quantise_colours(c, centres) for c in colors]
    view = {d: _in_key_view(depths[j], poses[0], poses[j], camera) for j, d in enumerate(DTTD_DISTANCES, 1)}
    in_view: dict[str, dict[int, float]] = {DEFAULT: {}, FLOW: {},
                                            "view": {d: float(v.mean()) for d, v in view.items()}}
    runs = {DEFAULT: PropagationParams(window=20, max_keys=1),
            "ctem default, --no-pose-refine": PropagationParams(window=20, max_keys=1, pose_refine=False),
            "ctem, --fill none": PropagationParams(window=20, max_keys=1, fill="none"),
            "ctem default, --complete 12": PropagationParams(window=20, max_keys=1, complete=12)}
    rows: dict[str, dict[int, tuple[float, float, float]]] = {}
    secs: dict[str, float] = {}
    for name, params in runs.items():
        key = KeyFrame.build(0, key_label, depths[0], poses[0], color=colors[0], depth_tol=params.depth_tol,
                             fill_all=params.fill == "flow")
        rows[name] = {}
        t0 = time.perf_counter()
        for j, d in enumerate(DTTD_DISTANCES, 1):
            res = propagate_frame(depths[j], poses[j], d, [key], camera, params, target_color=colors[j])
            m = res.label != 255
            rows[name][d] = (float(np.mean(res.label[m] == own[j][m])), float(m.mean()), res.coverage_valid_depth)
            if name == DEFAULT:
                in_view[DEFAULT][d] = float(m[view[d]].mean())
        secs[name] = (time.perf_counter() - t0) / len(DTTD_DISTANCES)
    rows[FLOW] = {}
    t0 = time.perf_counter()
    for j, d in enumerate(DTTD_DISTANCES, 1):
        lab = flow_label(colors[0], colors[j], key_label)
        m = lab != 255
        valid = depths[j] > 0
        rows[FLOW][d] = (float(np.mean(lab[m] == own[j][m])), float(m.mean()), float(m[valid].mean()))
        in_view[FLOW][d] = float(m[view[d]].mean())
        off = m & ~view[d]
        in_view.setdefault("flow outside", {})[d] = float(off.mean())
        in_view.setdefault("flow outside agreement", {})[d] = (float(np.mean(lab[off] == own[j][off])) if off.any()
                                                               else float("nan"))
    secs[FLOW] = (time.perf_counter() - t0) / len(DTTD_DISTANCES)
    rows["no warp"] = {d: (float(np.mean(key_label == own[j])), 1.0, 1.0) for j, d in enumerate(DTTD_DISTANCES, 1)}
    rows["share of the frame with depth"] = {d: (float("nan"), float(np.mean(depths[j] > 0)), 1.0)
                                             for j, d in enumerate(DTTD_DISTANCES, 1)}
    return rows, secs, in_view


def print_dttd(root: Path) -> None:
    rows, secs, in_view = dttd_rows(root)
    names = list(rows)
    print(f"\nDTTD v1 scene 002, key frame {DTTD_KEY} (k-means colour clusters), agreement (coverage of the whole "
          f"frame / of valid-depth pixels), 1280x720, --window 20 --max-keys 1")
    print("| frames from the key | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for d in DTTD_DISTANCES:
        print(f"| {d} | " + " | ".join(f"{rows[n][d][0]:.3f} ({rows[n][d][1]:.2f} / {rows[n][d][2]:.2f})"
                                       if n != "share of the frame with depth" else f"{rows[n][d][1]:.2f}"
                                       for n in names) + " |")
    print("| s per frame | " + " | ".join(f"{secs[n]:.3f}" if n in secs else "-" for n in names) + " |")
    print_in_view("DTTD", in_view["view"], in_view)
    new, flow = rows[DEFAULT], rows[FLOW]
    print("\nDTTD targets (ctem default agreement >= flow's, coverage of the whole frame >= flow's - 0.05):")
    for d in DTTD_DISTANCES:
        a_ok = new[d][0] >= flow[d][0]
        c_ok = new[d][1] >= flow[d][1] - 0.05
        print(f"  {d:>2} frames: agreement {new[d][0]:.3f} vs {flow[d][0]:.3f} -> {'met' if a_ok else 'MISSED'}"
              f" ({new[d][0] - flow[d][0]:+.3f}); coverage {new[d][1]:.2f} vs {flow[d][1]:.2f} - 0.05 -> "
              f"{'met' if c_ok else 'MISSED'} ({new[d][1] - flow[d][1] + 0.05:+.3f})")


def recording_proxy(path: Path, flow: bool = True) -> dict[str, dict[int, tuple[float, float]]]:
    """The colour-cluster proxy on a recording as imported (its poses through its stored extrinsic, its own K):
    the key at its first frame, ctem's defaults with ``--window 20 --max-keys 1`` (and, with ``flow``, DIS flow)
    at ``DTTD_DISTANCES``: {method: {distance: (agreement, coverage of the whole frame)}}."""
    from ctem.io.recording import Recording
    from ctem.labels.colour_clusters import colour_codebook, quantise_colours
    from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame

    params = PropagationParams(window=20, max_keys=1)
    rows: dict[str, dict[int, tuple[float, float]]] = {DEFAULT: {}, **({FLOW: {}} if flow else {})}
    with Recording(path) as rec:
        poses = rec.camera_poses()
        key_color = rec.color(0)
        centres = colour_codebook(key_color)
        key_label = quantise_colours(key_color, centres)
        key = KeyFrame.build(0, key_label, rec.depth(0), poses[0], color=key_color, depth_tol=params.depth_tol,
                             fill_all=True)
        for d in DTTD_DISTANCES:
            color = rec.color(d)
            own = quantise_colours(color, centres)
            labels = {DEFAULT: propagate_frame(rec.depth(d), poses[d], d, [key], rec.camera, params,
                                               target_color=color).label}
            if flow:
                labels[FLOW] = flow_label(key_color, color, key_label)
            for name, lab in labels.items():
                m = lab != 255
                rows[name][d] = (float(np.mean(lab[m] == own[m])), float(m.mean()))
    return rows


def print_dttd_imported(src: Path) -> None:
    """The proxy on the recording that the documented commands make of the excerpt (``make-calibration`` with its
    distortion, ``import-rgbd``: frames undistorted, K that of the undistorted frames, poses through the
    recording): ctem's defaults against DIS flow, key at the excerpt's first frame."""
    import tempfile

    from bench_calibrate import _import_dttd  # tools/ is this script's folder

    with tempfile.TemporaryDirectory(prefix="bench_dttd_") as work:
        rows = recording_proxy(_import_dttd(src, Path(work) / "coll"))
    print("\nDTTD imported by the documented commands (frames undistorted), the same proxy, agreement (coverage of "
          "the whole frame):")
    for d in DTTD_DISTANCES:
        (a, c), (fa, fc) = rows[DEFAULT][d], rows[FLOW][d]
        print(f"  {d:>2} frames: ctem default {a:.3f} ({c:.2f}), DIS flow {fa:.3f} ({fc:.2f}): agreement "
              f"{'met' if a >= fa else 'MISSED'} ({a - fa:+.3f})")


def print_in_view(name: str, share: dict[int, float], in_view: dict[str, dict[int, float]]) -> None:
    """The coverage of what the key saw: of the target pixels whose point lies in the key's field of view, the
    labelled share, ctem's default beside DIS flow's, against the coverage target measured there."""
    print(f"\n{name}: coverage of what the key saw (labelled share of the pixels in the key's view: the target "
          "pixels whose point, holes filled, projects into the key image)")
    print("| frames from the key | share of the frame in the key's view | ctem default | DIS flow | "
          "ctem >= flow - 0.05 |")
    print("|---|---|---|---|---|")
    for t, v in share.items():
        c, f = in_view[DEFAULT][t], in_view[FLOW][t]
        print(f"| {t} | {v:.2f} | {c:.3f} | {f:.3f} | {'met' if c >= f - 0.05 else 'MISSED'} ({c - f + 0.05:+.3f}) |")
    if "flow outside" in in_view:
        print("flow's labels outside the key's view (nothing the key saw; ctem leaves them unlabelled): "
              + ", ".join(f"{t} frames {in_view['flow outside'][t]:.2f} of the frame at agreement "
                          f"{in_view['flow outside agreement'][t]:.3f}" for t in share))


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
    ap.add_argument("--dttd", type=Path, default=ROOT.parent / "shared" / "data" / "dttd-scene002")
    ap.add_argument("--skip-7scenes", action="store_true")
    args = ap.parse_args(argv)
    keep_freed_memory()  # as the ctem command's process (ctem.allocator); ctem and flow are timed in this one
    for path in ([] if args.skip_7scenes else [args.data]) + [args.dttd]:
        if not path.is_dir():
            print(f"real data not available: {path} is absent")
            return 1
    set_quiet(True)
    if not args.skip_7scenes:
        print_7scenes(args.data)
    print_dttd(args.dttd)
    print_dttd_imported(args.dttd)
    return 0


def print_7scenes(data: Path) -> None:
    from ctem.io.importers import import_rgbd
    from ctem.io.importers.params import ImportRgbdParams
    from ctem.io.recording import Recording
    from ctem.labels.colour_clusters import colour_codebook, quantise_colours
    from ctem.labels.poses import choose_half_window, smoothed_camera_poses
    from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame

    work = Path(tempfile.mkdtemp(prefix="bench_propagation_real_"))
    try:
        out = import_rgbd(data, work / "coll", "redkitchen", params=ImportRgbdParams(format="7scenes")).path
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
            view = {t: _in_key_view(depths[t], auto[0], auto[t], rec.camera) for t in DISTANCES}
            in_view: dict[str, dict[int, float]] = {DEFAULT: {}, FLOW: {}}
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
                    if name in in_view:
                        in_view[name][t] = float(m[view[t]].mean())
                secs[name] = (time.perf_counter() - t0) / len(DISTANCES)
            rows[FLOW] = {}
            outside: dict[int, tuple[float, float, float]] = {}
            t0 = time.perf_counter()
            for t in DISTANCES:
                lab = flow_label(colors[0], colors[t], key_label)
                own = quantise_colours(colors[t], centres)
                m = lab != 255
                rows[FLOW][t] = (float(np.mean(lab[m] == own[m])), float(m.mean()))
                seen = view[t]
                in_view[FLOW][t] = float(m[seen].mean())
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
    print_in_view("7-Scenes", {t: outside[t][0] for t in (5, 10, 20)}, in_view)
    new, flow = rows[DEFAULT], rows[FLOW]
    print("\ntargets (ctem default agreement >= flow's, coverage >= flow's - 0.05, at 5, 10, 20 frames):")
    for t in (5, 10, 20):
        a_ok = new[t][0] >= flow[t][0]
        c_ok = new[t][1] >= flow[t][1] - 0.05
        print(f"  {t:>2} frames: agreement {new[t][0]:.3f} vs {flow[t][0]:.3f} -> {'met' if a_ok else 'MISSED'}"
              f" ({new[t][0] - flow[t][0]:+.3f}); coverage {new[t][1]:.2f} vs {flow[t][1]:.2f} - 0.05 -> "
              f"{'met' if c_ok else 'MISSED'} ({new[t][1] - flow[t][1] + 0.05:+.3f})")


if __name__ == "__main__":
    sys.exit(main())
