"""Label propagation on the synthetic yard: accuracy against ground truth as a function of the distance to
the key frame, beside an optical-flow baseline measured in the same run; end-to-end speed and peak memory;
key-frame planning against a key every 10th frame.

1. Accuracy. Each trial is annotated (from its ground truth) on frames 0 and 40 only and propagated with one
   key per target (``--max-keys 1``, window 20), so frame t is labelled from the key d = min(t, 40 - t)
   frames away, d = 1..20. Per distance: pixel accuracy on labelled pixels, coverage (labelled share of the
   pixels with valid depth) and mIoU (classes accumulated over the frames, mmseg convention), over both
   trials and both sides. The baseline labels the same pixels by OpenCV DIS optical flow (preset medium)
   chained frame by frame from the same key, with a nearest-neighbour label warp; its coverage counts the
   pixels that land inside the key image. Then the speed goal's race: run (a)'s collection propagated with the
   defaults against the flow baseline end to end (colour reads, DIS, label warp, label PNG writes), each in a
   fresh process, ``--race-rounds`` rounds interleaved, medians.
2. Speed. ``propagate_collection`` end to end (HDF5 reads, PNG writes, the report) with the synth's own
   annotations (a key every 10th frame, so 2 keys per target), each run in a fresh process: wall time, CPU
   time, target frames per second, peak resident memory. A palindromic trial 3x as long (the frames of the
   first trial forward, back, forward) shows that memory does not grow with trial length.
3. Key-frame plan. ``plan_keyframes`` with goal 95 % against a key every 10th frame (predicted coverage), and
   the coverage propagation actually gets from the planned keys.

The machine may be shared: the load average is printed before and after each timed run; CPU time is the
less load-sensitive figure.

    python tools/bench_propagation.py [--trials 2] [--frames 41] [--size 540x960] [--work DIR] [--keep]
        [--race-rounds 5] [--accuracy-only]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ctem.allocator import keep_freed_memory
from ctem.console import set_quiet

TARGETS = {"accuracy": 0.99, "coverage": 0.95, "fps": 25.0}
DEFAULT = "default (issue 16)"
METHODS: dict[str, dict] = {
    DEFAULT: {},
    "without residual alignment": {"residual_align": False},
    "geometry only (before)": {"residual_align": False, "fill": "none", "reject_mixed": False,
                               "pose_smoothing": 0.2},
}
"""The methods compared: PropagationParams fields that differ from the defaults (the default: pose smoothing auto,
residual alignment, fill flow, mixed pixels rejected; 'before' = the defaults until issue 16)."""


def residual_step_cost(yard: Path, repeats: int = 5) -> float:
    """Seconds per call of the residual step (:func:`refine_correspondence`) on the yard's frames 0 -> 5."""
    from ctem.io.recording import Recording
    from ctem.labels.propagation import KeyFrame
    from ctem.labels.propagation.residual import refine_correspondence
    from ctem.labels.propagation.warp import key_coordinates

    trial = sorted(p for p in (yard / "trials").iterdir() if p.is_dir())[0]
    with Recording(trial / "recording.h5") as rec:
        poses = rec.camera_poses()
        key = KeyFrame.build(0, np.zeros(rec.depth(0).shape, np.uint8), rec.depth(0), poses[0], color=rec.color(0))
        _, gx, gy = key_coordinates(rec.depth(5), rec.camera, np.linalg.inv(poses[0]) @ poses[5])
        color = rec.color(5)
        t0 = time.perf_counter()
        for _ in range(repeats):
            refine_correspondence(color, key.color, gx, gy, key.depth, 0.03)
        return (time.perf_counter() - t0) / repeats


# --- data ----------------------------------------------------------------------------------------------
def make_yard(work: Path, trials: int, frames: int, h: int, w: int, seed: int, sensor: str = "realistic") -> Path:
    from ctem.synth.generate import SynthParams, synth_collection

    root = work / f"yard_{sensor}"
    marker = work / f"yard_{sensor}.json"
    want = {"trials": trials, "frames": frames, "h": h, "w": w, "seed": seed, "sensor": sensor}
    if root.is_dir() and marker.is_file() and json.loads(marker.read_text()) == want:
        return root
    t0 = time.perf_counter()
    synth_collection(root, params=SynthParams(trials, frames, h, w, seed, sensor=sensor), overwrite=True)
    marker.write_text(json.dumps(want))
    print(f"synthetic yard ({sensor} sensor): {trials} trial(s) x {frames} frames at {w}x{h} in "
          f"{time.perf_counter() - t0:.0f} s")
    return root


def linked_collection(yard: Path, dest: Path, keys: dict[str, list[int]]) -> Path:
    """A collection sharing the yard's recordings and ground truth, annotated on ``keys[trial]`` from the
    ground truth."""
    from ctem.io.labels import read_label, write_label

    if dest.exists():
        shutil.rmtree(dest)
    (dest / "trials").mkdir(parents=True)
    shutil.copy(yard / "classes.json", dest / "classes.json")
    for trial, ks in keys.items():
        src, dst = yard / "trials" / trial, dest / "trials" / trial
        dst.mkdir()
        os.symlink(src / "recording.h5", dst / "recording.h5")
        os.symlink(src / "ground_truth", dst / "ground_truth")
        for k in ks:
            write_label(dst / "annotations" / f"{k:06d}.png", read_label(src / "ground_truth" / f"{k:06d}.png"))
    return dest


def palindrome_trial(yard: Path, dest: Path, repeats: int = 3) -> Path:
    """A collection with one trial: the first trial's frames forward, backward, forward, ... (poses kept
    consistent: mocap written at the camera stamps), annotated every 10th frame from the ground truth."""
    from ctem.geometry.se3 import to_quat_trans
    from ctem.io.labels import read_label, write_label
    from ctem.io.recording import CameraInfo, Recording, RecordingWriter

    trial = sorted(p.name for p in (yard / "trials").iterdir())[0]
    if dest.exists():
        shutil.rmtree(dest)
    (dest / "trials").mkdir(parents=True)
    shutil.copy(yard / "classes.json", dest / "classes.json")
    tdir = dest / "trials" / "long"
    with Recording(yard / "trials" / trial / "recording.h5") as rec:
        n = rec.num_frames
        order = []
        for r in range(repeats):
            seq = list(range(n)) if r % 2 == 0 else list(range(n - 2, 0, -1))
            order += seq
        poses = rec.camera_poses()
        T_bc = rec.info.T_body_camera
        info = CameraInfo(K=rec.info.K, width=rec.info.width, height=rec.info.height,
                          depth_scale=rec.info.depth_scale, T_body_camera=T_bc, clock_offset=0.0)
        stamps = 0.2 * np.arange(len(order))
        body = [to_quat_trans(poses[i] @ np.linalg.inv(T_bc)) for i in order]
        with RecordingWriter(tdir / "recording.h5", "long", info) as w:
            w.set_mocap(stamps, np.array(body))
            for j, i in enumerate(order):
                w.add_frame(rec.color(i), rec.depth_raw(i), float(stamps[j]))
                if j % 10 == 0:
                    write_label(tdir / "annotations" / f"{j:06d}.png",
                                read_label(yard / "trials" / trial / "ground_truth" / f"{i:06d}.png"))
    return dest


# --- accuracy ------------------------------------------------------------------------------------------
def _cm(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, k: int) -> np.ndarray:
    m = mask & (pred != 255) & (gt != 255)
    return np.bincount(gt[m].astype(np.int64) * k + pred[m], minlength=k * k).reshape(k, k)


def _miou(cm: np.ndarray) -> float:
    tp = np.diag(cm).astype(np.float64)
    union = cm.sum(0) + cm.sum(1) - tp
    return float(np.mean(tp[union > 0] / union[union > 0])) if np.any(union > 0) else float("nan")


def flow_labels(rec, key: int, targets: list[int], key_label: np.ndarray):
    """Yield (target, label) for ``targets`` (ordered away from ``key``), labels warped by chained DIS flow."""
    import cv2

    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    H, W = key_label.shape
    gx, gy = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    mx, my = gx.copy(), gy.copy()  # position in the key of each pixel of the previous frame
    prev = cv2.cvtColor(rec.color(key), cv2.COLOR_RGB2GRAY)
    for t in targets:
        cur = cv2.cvtColor(rec.color(t), cv2.COLOR_RGB2GRAY)
        f = dis.calc(cur, prev, None)  # cur(p) ~ prev(p + f(p))
        px, py = gx + f[..., 0], gy + f[..., 1]
        nx = cv2.remap(mx, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        ny = cv2.remap(my, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        mx, my = nx, ny
        with np.errstate(invalid="ignore"):
            inside = (mx >= -0.5) & (mx < W - 0.5) & (my >= -0.5) & (my < H - 0.5)
        ui = np.where(inside, np.floor(mx + 0.5), 0).astype(np.int64)
        vi = np.where(inside, np.floor(my + 0.5), 0).astype(np.int64)
        lab = np.where(inside, key_label[vi, ui], 255).astype(np.uint8)
        prev = cur
        yield t, lab


def _in_view(rec, poses: np.ndarray, t: int, keys: list[int], valid: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of frame t with depth that project into at least one key image (geometry only)."""
    from ctem.geometry.se3 import apply, invert

    cam = rec.camera
    pts = apply(poses[t], cam.backproject_depth(rec.depth(t)))
    seen = np.zeros(valid.shape, bool)
    for k in keys:
        uv, z = cam.project(apply(invert(poses[k]), pts))
        seen |= cam.in_image(uv) & (z > 0)
    return seen & valid


def _add(table: dict, d: int, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, seen: np.ndarray, k: int) -> None:
    """Count a frame into ``table[d]``: its valid-depth pixels, and apart its pixels without depth ("hole_*")."""
    e = table.setdefault(d, {"cm": np.zeros((k, k), np.int64), "lab": 0, "valid": 0, "seen": 0, "n": 0,
                             "hole_cm": np.zeros((k, k), np.int64), "hole_lab": 0, "holes": 0, "all_lab": 0,
                             "all": 0})
    e["cm"] += _cm(pred, gt, valid, k)
    e["lab"] += int(np.count_nonzero(valid & (pred != 255)))
    e["valid"] += int(np.count_nonzero(valid))
    e["seen"] += int(np.count_nonzero(seen))
    e["n"] += 1
    hole = ~valid & (gt != 255)
    e["hole_cm"] += _cm(pred, gt, hole, k)
    e["hole_lab"] += int(np.count_nonzero(hole & (pred != 255)))
    e["holes"] += int(np.count_nonzero(hole))
    e["all_lab"] += int(np.count_nonzero(pred != 255))
    e["all"] += int(pred.size)


def accuracy_by_distance(yard: Path, work: Path, frames: int, params: dict) -> tuple[dict, dict, dict, dict]:
    """Run A: one key (frames 0 and 40), ours and flow by distance 1..20. Run B: keys every 20 frames, two
    keys per target (before and after), ours by distance to the nearest key 1..10. ``params``: the
    PropagationParams fields that differ from the defaults."""
    from ctem.io.classes import ClassMap
    from ctem.io.labels import read_label
    from ctem.io.recording import Recording
    from ctem.labels.propagation import PropagationParams, propagate_collection

    trials = sorted(p.name for p in (yard / "trials").iterdir() if p.is_dir())
    far = min(40, frames - 1)
    sparse = linked_collection(yard, work / "one_key", {t: [0, far] for t in trials})
    t0 = time.perf_counter()
    propagate_collection(sparse, params=PropagationParams(max_keys=1, window=20, **params))
    prop_s = time.perf_counter() - t0
    pair = linked_collection(yard, work / "two_keys", {t: list(range(0, frames, 20)) for t in trials})
    propagate_collection(pair, params=PropagationParams(max_keys=2, window=20, **params))
    k = ClassMap.load(yard / "classes.json").num_classes
    ours: dict[int, dict] = {}
    flow: dict[int, dict] = {}
    both: dict[int, dict] = {}
    flow_s, flow_n = 0.0, 0
    for trial in trials:
        tdir, pdir = sparse / "trials" / trial, pair / "trials" / trial
        with Recording(tdir / "recording.h5") as rec:
            poses = rec.camera_poses()
            for key, targets in ((0, list(range(1, far // 2 + 1))), (far, list(range(far - 1, far // 2 - 1, -1)))):
                key_label = read_label(tdir / "annotations" / f"{key:06d}.png")
                tf = time.perf_counter()
                for t, lab in flow_labels(rec, key, targets, key_label):
                    flow_s += time.perf_counter() - tf
                    flow_n += 1
                    if not (key == far and t == far // 2):  # the middle frame is labelled from the first key
                        gt = read_label(tdir / "ground_truth" / f"{t:06d}.png")
                        valid = rec.depth(t) > 0
                        seen = _in_view(rec, poses, t, [key], valid)
                        _add(ours, abs(t - key), read_label(tdir / "labels" / f"{t:06d}.png"), gt, valid, seen, k)
                        _add(flow, abs(t - key), lab, gt, valid, seen, k)
                    tf = time.perf_counter()
            report = json.loads((pdir / "propagation.json").read_text())
            for f in report["frames"]:
                if f["is_key"] or not f["keys"]:
                    continue
                t = f["frame"]
                gt = read_label(pdir / "ground_truth" / f"{t:06d}.png")
                valid = rec.depth(t) > 0
                seen = _in_view(rec, poses, t, f["keys"], valid)
                d = min(abs(t - kk) for kk in f["keys"])
                _add(both, d, read_label(pdir / "labels" / f"{t:06d}.png"), gt, valid, seen, k)
    speed = {"ours_s": prop_s, "ours_targets": len(trials) * (far - 1), "flow_s": flow_s, "flow_targets": flow_n}
    return ours, flow, both, speed


def _scores(e: dict) -> tuple[float, float, float, float]:
    """(accuracy, coverage of valid-depth pixels, mIoU, share of valid-depth pixels in view of the keys)."""
    cm = e["cm"]
    return (float(np.trace(cm) / max(1, cm.sum())), e["lab"] / max(1, e["valid"]), _miou(cm),
            e["seen"] / max(1, e["valid"]))


def _hole_scores(e: dict) -> tuple[float, float]:
    """(accuracy, coverage) of the pixels without depth."""
    cm = e["hole_cm"]
    return float(np.trace(cm) / max(1, cm.sum())), e["hole_lab"] / max(1, e["holes"])


def _merge(entries: list[dict]) -> dict:
    out = {"cm": 0, "lab": 0, "valid": 0, "seen": 0, "n": 0, "hole_cm": 0, "hole_lab": 0, "holes": 0, "all_lab": 0,
           "all": 0}
    for e in entries:
        for key in out:
            out[key] = out[key] + e[key]
    return out


# --- speed ---------------------------------------------------------------------------------------------
def _vm_hwm_mb() -> float:
    """Peak resident memory of this process (VmHWM; ru_maxrss would include the parent's before exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def flow_collection(root: Path, out: Path, window: int = 20) -> tuple[int, int]:
    """The DIS flow baseline end to end on a collection, as a user of a flow tool would run it: every target
    within ``window`` of an annotated frame labelled by flow chained from its nearest key (colour reads, DIS, label
    warp, label PNG writes under ``out``). Returns (targets, frames)."""
    from ctem.io.labels import read_label, write_label
    from ctem.io.recording import Recording

    targets = frames = 0
    for tdir in sorted(p for p in (root / "trials").iterdir() if p.is_dir()):
        keys = sorted(int(p.stem) for p in (tdir / "annotations").glob("*.png"))
        with Recording(tdir / "recording.h5") as rec:
            n = rec.num_frames
            frames += n
            near: dict[int, list[int]] = {}
            for t in range(n):
                k = min(keys, key=lambda k: (abs(t - k), k))
                if t != k and abs(t - k) <= window:
                    near.setdefault(k, []).append(t)
            for k, ts in near.items():
                label = read_label(tdir / "annotations" / f"{k:06d}.png")
                for side in ([t for t in ts if t > k], sorted((t for t in ts if t < k), reverse=True)):
                    for t, lab in flow_labels(rec, k, side, label):
                        write_label(out / tdir.name / f"{t:06d}.png", lab)
                        targets += 1
    return targets, frames


def _child(args: dict) -> None:
    """Run one propagation (or, with ``flow``, the flow baseline) in this (fresh) process and print its figures as
    JSON. Both runs get the allocator of the ``ctem`` command's process (:mod:`ctem.allocator`)."""
    set_quiet(True)
    keep_freed_memory()
    from ctem.labels.propagation import PropagationParams, propagate_collection

    rss0 = _vm_hwm_mb()
    load0 = os.getloadavg()[0]
    c0, w0 = time.process_time(), time.perf_counter()
    if args.get("flow"):
        targets, frames = flow_collection(Path(args["root"]), Path(args["flow"]))
    else:
        r = propagate_collection(args["root"], params=PropagationParams(workers=args["workers"], **args["params"]),
                                 overwrite=True)
        targets, frames = sum(t.summary["targets"] for t in r.trials), sum(t.summary["frames"] for t in r.trials)
    wall = time.perf_counter() - w0
    cpu = time.process_time() - c0
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = {
        "wall": wall,
        "cpu": cpu + ch.ru_utime + ch.ru_stime,
        "targets": targets,
        "frames": frames,
        "rss_start_mb": rss0,
        "rss_peak_mb": _vm_hwm_mb(),
        "child_rss_peak_mb": ch.ru_maxrss / 1024,
        "load": [load0, os.getloadavg()[0]],
    }
    print(json.dumps(out))


def timed_run(root: Path, workers: int, params: dict | None = None, flow: Path | None = None) -> dict:
    """One run in a fresh process: propagation with ``params``, or the flow baseline writing under ``flow``."""
    cmd = [sys.executable, __file__, "--child", json.dumps({"root": str(root), "workers": workers,
                                                            "params": params or {},
                                                            "flow": str(flow) if flow else None})]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise SystemExit(f"timed run failed:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def race(root: Path, flow_out: Path, repeats: int) -> None:
    """Run (a)'s collection (one key per target) propagated with the defaults against the flow baseline end to
    end, each in a fresh process, ``repeats`` rounds interleaved: the speed goal's figures."""
    ours, flow = [], []
    for _ in range(repeats):
        ours.append(timed_run(root, 1, {"max_keys": 1, "window": 20}))
        flow.append(timed_run(root, 1, flow=flow_out))
    rate = {name: sorted(r["targets"] / r["wall"] for r in rs) for name, rs in (("ours", ours), ("flow", flow))}
    med = {name: v[len(v) // 2] for name, v in rate.items()}
    print(f"speed, run (a)'s collection ({ours[0]['targets']} targets, 1 key, --window 20), end to end in a fresh "
          f"process each (HDF5 reads, PNG writes), {repeats} round(s) interleaved, median (range) targets/s: ctem "
          f"default {med['ours']:.1f} ({rate['ours'][0]:.1f}-{rate['ours'][-1]:.1f}), DIS flow (medium, chained, "
          f"label PNGs written) {med['flow']:.1f} ({rate['flow'][0]:.1f}-{rate['flow'][-1]:.1f}); ratio "
          f"{med['ours'] / med['flow']:.2f}x (goal >= 1.0x: {'met' if med['ours'] >= med['flow'] else 'NOT met'})")


# --- main ----------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--frames", type=int, default=41)
    ap.add_argument("--size", default="540x960", help="HxW")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", type=Path, default=None, help="work folder (kept; the yard is reused when it matches)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary work folder")
    ap.add_argument("--repeats", type=int, default=3, help="rounds of the end-to-end speed runs (medians printed)")
    ap.add_argument("--race-rounds", type=int, default=5,
                    help="rounds of the race against the flow baseline (section 1; medians printed)")
    ap.add_argument("--accuracy-only", action="store_true", help="section 1 only (no speed runs, no key plan)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(json.loads(args.child))
        return 0
    set_quiet(True)
    h, w = (int(v) for v in args.size.lower().split("x"))
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_propagation_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")
    try:
        yards = {sensor: make_yard(work, args.trials, args.frames, h, w, args.seed, sensor)
                 for sensor in ("ideal", "realistic")}
        yard = yards["realistic"]
        print(f"\n1. accuracy against the ground truth, {args.trials} trial(s) at {w}x{h}: 'acc/cov' = accuracy on "
              f"labelled pixels / coverage of valid-depth pixels; (a) one key per target (annotated frames 0 and 40, "
              f"--max-keys 1) by distance d; flow = OpenCV DIS (medium) chained from the key; (b) two keys per "
              f"target (annotated every 20th frame), all targets within 10 frames of a key")
        shown = [d for d in (1, 2, 3, 5, 10, 15, 20) if d <= min(40, args.frames - 1) // 2]
        head = f"{'sensor':<10} {'method':<28}" + "".join(f"{'d=' + str(d):>14}" for d in shown)
        print(head + f" | {'(b) d<=10 acc':>13} {'cov':>7} {'frame':>7} | ahead of flow from d=3")
        summary, holes = {}, {}
        for sensor, root in yards.items():
            flow_row = None
            for name, prm in METHODS.items():
                ours, flow, both, sp = accuracy_by_distance(root, work, args.frames, prm)
                cells = []
                behind = []
                for d in shown:
                    a_, c_, _, _ = _scores(ours[d])
                    cells.append(f"{a_:.2%}/{c_:.0%}")
                for d in sorted(ours):
                    if d >= 3 and ours[d]["lab"] > 0 and not _scores(ours[d])[0] > _scores(flow[d])[0]:
                        behind.append(d)
                b10 = _merge([both[d] for d in both if d <= 10])
                a10, c10, _, _ = _scores(b10)
                f10 = b10["all_lab"] / max(1, b10["all"])
                summary[(sensor, name)] = (a10, c10, behind, sp)
                if name == DEFAULT:  # the methods without residual alignment label no hole (fill="flow" needs it)
                    holes[sensor] = (_hole_scores(_merge([ours[d] for d in ours if d <= 10])),
                                     _hole_scores(_merge([flow[d] for d in flow if d <= 10])), _hole_scores(b10))
                print(f"{sensor:<10} {name:<28}" + "".join(f"{c:>14}" for c in cells)
                      + f" | {a10:>13.3%} {c10:>7.2%} {f10:>7.2%} | "
                      f"{'yes' if not behind else 'no, not at ' + str(behind)}")
                flow_row = flow
            print(f"{sensor:<10} {'DIS flow (medium, chained)':<28}"
                  + "".join(f"{_scores(flow_row[d])[0]:.2%}/{_scores(flow_row[d])[1]:.0%}".rjust(14) for d in shown))
        for sensor, ((a, c), (fa, fc), (ba, bc)) in holes.items():
            print(f"{sensor:<10} pixels without depth (not counted above), within 10 frames, against the ground "
                  f"truth: run (a) default {a:.2%}/{c:.0%}, DIS flow {fa:.2%}/{fc:.0%}; run (b) default "
                  f"{ba:.2%}/{bc:.0%}")
        a10, c10, behind, sp = summary[("realistic", DEFAULT)]
        print(f"targets (realistic sensor, default method): within 10 frames accuracy {a10:.3%} (>= 99.0 %: "
              f"{'met' if a10 >= 0.99 else 'NOT met'}), coverage {c10:.2%} (>= 95 %: "
              f"{'met' if c10 >= 0.95 else 'NOT met'}); ahead of flow at every distance from 3 on: "
              f"{'yes' if not behind else 'no, not at ' + str(behind)}")
        for (sensor, name), (_, _, _, sp) in summary.items():
            print(f"speed in run (a), {sensor}, {name}: propagation {sp['ours_targets'] / sp['ours_s']:.1f} targets/s "
                  f"(1 key, 1 process, end to end), flow baseline {sp['flow_targets'] / sp['flow_s']:.1f} targets/s "
                  f"(colour read + DIS + warp, no PNG writes); ratio "
                  f"{(sp['ours_targets'] / sp['ours_s']) / (sp['flow_targets'] / sp['flow_s']):.2f}x")
        step = residual_step_cost(yard)
        print(f"the residual step alone (refine_correspondence, one key, {w}x{h}): {1000 * step:.1f} ms per frame "
              f"and key")
        race(work / "one_key", work / "flow_labels", args.race_rounds)
        if args.accuracy_only:
            return 0

        print(f"\n2. speed end to end (HDF5 reads, PNG writes, report), keys every 10th frame = 2 keys per target, "
              f"{w}x{h}, each run in a fresh process, {args.repeats} round(s) over all runs (interleaved, so that "
              f"the machine's swings fall on every run alike): median and range")
        print(f"{'run':<36} {'workers':>7} {'targets':>7} {'wall s':>7} {'targets/s':>9} {'range':>11} {'CPU s':>6} "
              f"{'targets/CPU-s':>13} {'peak RSS MB':>11} {'load before/after':>17}")
        geo = METHODS["geometry only (before)"]
        runs = [("yard", yard, 1, {}), ("yard", yard, 2, {}), ("yard, no residual", yard, 1, geo),
                ("yard, no residual", yard, 2, geo)]
        long = palindrome_trial(yard, work / "long", repeats=5)
        runs += [("palindrome 5x", long, 1, {}), ("palindrome 5x", long, 2, {}),
                 ("palindrome, no residual", long, 1, geo), ("palindrome, no residual", long, 2, geo)]
        rounds: dict[tuple[str, int], list[dict]] = {}
        for _ in range(args.repeats):
            for name, root, nw, prm in runs:
                rounds.setdefault((name, nw), []).append(timed_run(root, nw, prm))
        results = {}
        for (name, nw), rs in rounds.items():
            rates = sorted(r["targets"] / r["wall"] for r in rs)
            r = sorted(rs, key=lambda r: r["wall"])[len(rs) // 2]  # the median (even count: slower middle)
            rss = max(max(x["rss_peak_mb"], x["child_rss_peak_mb"]) for x in rs)
            r = {**r, "rate": r["targets"] / r["wall"], "rss": rss}  # the targets are the same in every round
            results[(name, nw)] = r
            print(f"{name + ' (' + str(r['frames']) + ' frames)':<36} {nw:>7} {r['targets']:>7} {r['wall']:>7.2f} "
                  f"{r['rate']:>9.1f} {f'{rates[0]:.1f}-{rates[-1]:.1f}':>11} {r['cpu']:>6.2f} "
                  f"{r['targets'] / r['cpu']:>13.1f} {r['rss']:>11.0f} {r['load'][0]:>8.1f}/{r['load'][1]:<8.1f}")
        short, lng = results[("yard", 1)], results[("palindrome 5x", 1)]
        print(f"peak RSS with {lng['frames']} frames / with {short['frames']} frames: "
              f"{lng['rss'] / short['rss']:.2f} (imports alone: {short['rss_start_mb']:.0f} MB)")
        for label in ("yard", "yard, no residual", "palindrome 5x", "palindrome, no residual"):
            best = max(r["rate"] for (name, _), r in results.items() if name == label)
            two = results[(label, 2)]
            verdict = ""
            if label == "palindrome, no residual":  # long enough that the workers' start-up is a small share
                verdict = "; >= 25 without residual alignment: " + ("met" if best >= 25 else "NOT met on this load")
            elif label.startswith("yard"):
                verdict = "; a short trial: the fresh processes' start-up is a large share of it"
            print(f"{label}: best median {best:.1f} target frames/s (wall; {2 * two['targets'] / two['cpu']:.1f} "
                  f"from CPU time with 2 cores free){verdict}")
        ratio = results[("palindrome 5x", 1)]["rate"] / results[("palindrome, no residual", 1)]["rate"]
        print(f"residual alignment end to end: {ratio:.2f}x the speed without it ({lng['frames']} frames, 1 worker, "
              f"medians)")

        print("\n3. key-frame plan against a key every 10th frame (predicted coverage of every frame's valid pixels; "
              "actual = propagate-labels with the planned keys, annotated from the ground truth)")
        from ctem.labels.keyframes import KeyframePlanParams, plan_keyframes
        from ctem.labels.propagation import propagate_collection

        print(f"{'trial':<10} {'goal':>6} {'plan keys':>9} {'pred min':>8} {'pred mean':>9} {'actual min':>10} "
              f"{'actual mean':>11} | {'every 10 keys':>13} {'pred min':>8} {'pred mean':>9}")
        plans = [p.to_json() for p in plan_keyframes(yard, params=KeyframePlanParams(coverage=0.95), write=False).plans]
        rows = [(p, 0.95) for p in plans]
        for p in plans:  # the goal that annotating every 10th frame reaches, planned
            goal = p["baseline"]["min_coverage"]
            plan = plan_keyframes(yard, params=KeyframePlanParams(coverage=goal), trials=[p["trial"]], write=False)
            rows.append((plan.plans[0].to_json(), goal))
        for i, (p, goal) in enumerate(rows):
            planned = linked_collection(yard, work / f"planned{i}", {p["trial"]: p["key_frames"]})
            cov = [f["coverage_valid_depth"] for f in propagate_collection(planned).trials[0].frames]
            b = p["baseline"]
            print(f"{p['trial']:<10} {goal:>6.1%} {len(p['key_frames']):>9} {p['predicted']['min_coverage']:>8.2%} "
                  f"{p['predicted']['mean_coverage']:>9.2%} {min(cov):>10.2%} {np.mean(cov):>11.2%} | "
                  f"{len(b['key_frames']):>13} {b['min_coverage']:>8.2%} {b['mean_coverage']:>9.2%}")
        print(f"machine load average at end: {os.getloadavg()[0]:.1f}")
    finally:
        if args.work is None and not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        elif args.keep:
            print(f"work folder kept: {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
