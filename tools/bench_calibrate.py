"""``ctem calibrate`` against the truth: synthetic yards (``--sensor realistic``: its planted calibration bias, then an
extra planted 30 mm / 3 degree error), a steady-arc trial (what it leaves unobservable) and the 7-Scenes excerpt
and the DTTD excerpt (each a planted 20 mm / 2 degree error; ``--real-only`` runs these two alone).

Per trial: the error of the estimate in the observable directions (largest rotation error about a body axis,
largest translation error along one, the clock-offset error), which directions were unobservable, seconds; as the
baseline measured in the same run, the prior's error (no calibration) and ``estimate-clock-offset``'s offset error;
then the ratio. Goals (issue 29): 1 mm, 0.05 degree, 2 ms on the yard; 3 mm, 0.3 degree on real data; 60 s for a
100-frame 960x540 trial. The machine is shared: seconds are noisy.

    python tools/bench_calibrate.py [--quick] [--trials 8] [--frames 100] [--size 540x960] [--points 2000]
                                    [--max-frames 60] [--max-pairs 150]

``--quick``: 2 trials of 40 frames at 135x240 with 600 points a frame (a few minutes on a shared 2-core machine).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.spatial.transform import Rotation

from ctem.console import set_quiet
from ctem.io.classes import default_ctem
from ctem.io.recording import Recording
from ctem.labels.calibrate import CalibrateParams, correction, run_calibrate
from ctem.labels.clock import ClockOffsetParams, estimate_clock_offset
from ctem.synth.generate import SynthParams, make_trial, synth_collection, write_trial

ROOT = Path(__file__).resolve().parents[1]
OFFSET = 0.03


def plant(path: Path, mm: float, deg: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    d *= mm / 1000.0 / np.linalg.norm(d)
    a = rng.normal(size=3)
    a *= np.radians(deg) / np.linalg.norm(a)
    E = np.eye(4)
    E[:3, :3] = Rotation.from_rotvec(a).as_matrix()
    E[:3, 3] = d
    with h5py.File(path, "r+") as f:
        T = np.array(f["camera"].attrs["T_body_camera"])
        f["camera"].attrs["T_body_camera"] = T @ E


def errors(cal, T_true: np.ndarray, offset: float | None) -> tuple[float, float, float, float, float]:
    """(rotation error deg, translation error mm, offset error ms; prior's rotation deg, translation mm) with
    the errors taken over the observable parameters only (nan when none)."""
    e = correction(T_true, cal.T_body_camera)
    e0 = correction(T_true, cal.T_body_camera_prior)
    obs = np.array([p["observable"] for p in cal.parameters[:6]])
    rot = float(np.max(np.abs(e[:3][obs[:3]]))) if obs[:3].any() else float("nan")
    trans = float(np.max(np.abs(e[3:][obs[3:]]))) if obs[3:].any() else float("nan")
    off = (cal.clock_offset - offset) * 1e3 if offset is not None else float("nan")
    return rot, trans, off, float(np.max(np.abs(e0[:3]))), float(np.max(np.abs(e0[3:])))


def true_rig(path: Path) -> np.ndarray:
    import json

    with Recording(path) as rec:
        return np.asarray(json.loads(rec.attrs["root"]["source"])["true_T_body_camera"])


def true_registration(path: Path) -> np.ndarray:
    """The realistic sensor's depth registration error (deg about the colour camera's x and y)."""
    import json

    with Recording(path) as rec:
        return np.asarray(json.loads(rec.attrs["root"]["source"])["true_depth_registration_deg"])


def registration_error(cal, truth: np.ndarray) -> float:
    """Largest error (deg) of the estimated registration about the camera's x or y (nan when not estimated or
    not observable)."""
    rows = cal.parameters[7:]
    if not all(p["estimated"] and p["observable"] for p in rows):
        return float("nan")
    return float(np.max(np.abs([p["estimate_rel"] for p in rows] - truth)))


def arc_collection(root: Path, frames: int, h: int, w: int, seed: int) -> Path:
    """One trial on a steady arc (constant speed and turn rate) over level poses: the realistic sensor."""
    synth_collection(root, params=SynthParams(1, 2, h, w, seed=seed, key_every=1000, clock_offset=OFFSET))
    trial = make_trial(seed, 0, frames, h, w, default_ctem(), OFFSET, "realistic")
    trial.path.height_at = None
    yaw = 0.12 * trial.path.times
    trial.path.yaw = yaw
    trial.path.xy = np.stack([4.0 + 1.6 * np.sin(yaw), 3.0 - 1.6 * np.cos(yaw)], -1)
    tmp = root / "build"
    write_trial(trial, tmp, seed, 0, 1000)
    os.replace(tmp / "recording.h5", root / "trials" / "trial_000" / "recording.h5")
    shutil.rmtree(tmp)
    return root


DTTD_WEAK = 20.0
"""``--weak`` for DTTD: its 60 frames (5 s of a hand-held rig) determine no direction within 5 goals (best 9 goals:
1 mm / 0.05 deg / 2 ms each), so at the default every direction is unobservable and calibrate refuses."""
DTTD_COLUMNS = {"version": 1, "stamp": "timestamp", "tx": "camera_Position_X", "ty": "camera_Position_Y",
                "tz": "camera_Position_Z", "qx": "camera_Rotation_X", "qy": "camera_Rotation_Y",
                "qz": "camera_Rotation_Z", "qw": "camera_Rotation_W", "frame": "Frame"}
"""DTTD's pose columns, as docs/recording-and-import.md maps them."""


def _import_7scenes(src: Path, root: Path) -> Path:
    from ctem.io.importers import import_rgbd
    from ctem.io.importers.params import ImportRgbdParams

    import_rgbd(src, root, "real", params=ImportRgbdParams(format="7scenes"))
    return root / "trials" / "real" / "recording.h5"


def _import_dttd(src: Path, root: Path) -> Path:
    """The documented commands: make-calibration (the extrinsic inverted), import-rgbd with the column mapping."""
    import json

    from ctem.cli import main as ctem_main

    setup = root.parent / f"{root.name}_setup"
    setup.mkdir(parents=True, exist_ok=True)
    (setup / "columns.json").write_text(json.dumps(DTTD_COLUMNS))
    for args in (["make-calibration", setup / "cal.json", "--K", src / "camera/intrinsic.txt", "--distortion",
                  src / "camera/distortion.txt", "--T-body-camera", src / "camera/extrinsic.txt", "--invert-T",
                  "--depth-scale", "1000", "--overwrite"],
                 ["import-rgbd", src, root, "--trial", "real", "--format", "folder", "--calibration",
                  setup / "cal.json", "--mocap", src / "synchronized_camera_poses.csv", "--mocap-columns",
                  setup / "columns.json", "--color-dir", "data", "--depth-dir", "data", "--color-glob",
                  "*_color.jpg", "--depth-glob", "*_depth.png"]):
        if ctem_main(["-q", *map(str, args)]) != 0:
            raise SystemExit(f"DTTD import failed: ctem {args[0]}")
    return root / "trials" / "real" / "recording.h5"


def proxy_agreement(path: Path) -> dict[int, float]:
    """Propagation agreement on a recording as imported (its poses through its stored extrinsic) by the proxy of
    ``bench_propagation_real.py`` (:func:`recording_proxy`: key at its first frame labelled by its own colour
    clusters, ctem's defaults, ``--window 20 --max-keys 1``), by distance from the key."""
    from bench_propagation_real import DEFAULT, recording_proxy  # tools/ is this script's folder

    return {d: a for d, (a, _) in recording_proxy(path, flow=False)[DEFAULT].items()}


def real_table(name: str, src: Path, load, work: Path, points: int, weak: float) -> tuple[Table, str]:
    """A planted 20 mm / 2 deg error on the given extrinsic, extrinsic only (no clock, depth only), against the
    given extrinsic and against the estimate from the recording without a planted error; and a line with the
    propagation agreement (:func:`proxy_agreement`) with the given extrinsic, the planted one, and the planted one
    after ``calibrate --store`` (issue 29: within 0.005 of the given's)."""
    real = Table(title=f"real data {name} ({src.name}): planted 20 mm / 2 deg, extrinsic only, depth only, "
                       f"--weak {weak:g}")
    for col in ("against", "rot err deg", "trans err mm", "unobservable", "s"):
        real.add_column(col, justify="right")
    rp = CalibrateParams(clock=False, photometric=0.0, points=points, weak=weak)
    cals = {}
    agree: dict[str, dict[int, float]] = {}
    T_given = None
    for kind, planted in (("given", False), ("planted", True)):
        root = work / f"real_{name}_{kind}"
        path = load(src, root)
        if T_given is None:
            T_given = Recording(path).info.T_body_camera.copy()
        if planted:
            plant(path, 20.0, 2.0, seed=7)
        agree[kind] = proxy_agreement(path)
        t1 = time.perf_counter()
        cals[kind] = (run_calibrate(root, params=rp, store=planted).trials[0], time.perf_counter() - t1)
        if planted:
            agree["planted, then calibrate --store"] = proxy_agreement(path)

    def at(a: dict[int, float]) -> str:
        return " / ".join(f"{a[d]:.3f}" for d in sorted(a))

    given, stored = agree["given"], agree["planted, then calibrate --store"]
    line = (f"{name}: propagation agreement at {' / '.join(map(str, sorted(given)))} frames (key frame 0 labelled "
            "by its colour clusters, defaults, --window 20 --max-keys 1): "
            + "; ".join(f"{kind} extrinsic {at(a)}" for kind, a in agree.items())
            + "; after --store minus given: " + " / ".join(f"{stored[d] - given[d]:+.3f}" for d in sorted(stored))
            + " (goal: within 0.005)")
    cal, sec = cals["planted"]
    for against, T in (("the given extrinsic", T_given), ("the estimate without a planted error",
                                                           cals["given"][0].T_body_camera)):
        rot, trans, _, _, _ = errors(cal, T, None)
        real.add_row(against, f"{rot:.3f}", f"{trans:.2f}", str(sum(not p["observable"] for p in cal.parameters[:6])),
                     f"{sec:.0f}")
    rot, trans, _, _, _ = errors(cals["given"][0], T_given, None)
    real.add_row("no planted error, against the given", f"{rot:.3f}", f"{trans:.2f}",
                 str(sum(not p["observable"] for p in cals["given"][0].parameters[:6])), f"{cals['given'][1]:.0f}")
    return real, line


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--size", default="540x960")
    ap.add_argument("--points", type=int, default=CalibrateParams.default("points"))
    ap.add_argument("--max-frames", type=int, default=CalibrateParams.default("max_frames"))
    ap.add_argument("--max-pairs", type=int, default=CalibrateParams.default("max_pairs"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--real", type=Path, default=ROOT.parent / "shared" / "data" / "7scenes-redkitchen")
    ap.add_argument("--dttd", type=Path, default=ROOT.parent / "shared" / "data" / "dttd-scene002")
    ap.add_argument("--real-only", action="store_true", help="only the real recordings (no yard, no arc)")
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.frames, args.size, args.points = 2, 40, "135x240", 600
    h, w = (int(v) for v in args.size.split("x"))
    params = CalibrateParams(points=args.points, max_frames=args.max_frames, max_pairs=args.max_pairs)
    set_quiet(True)
    console = Console(width=160)
    work = Path(tempfile.mkdtemp(prefix="bench_calibrate_"))
    try:
        if not args.real_only:
            yard = work / "yard"
            t0 = time.perf_counter()
            synth_collection(yard, params=SynthParams(args.trials, args.frames, h, w, seed=args.seed,
                                                      key_every=args.frames, clock_offset=OFFSET))
            console.print(f"synth: {args.trials} trials x {args.frames} frames at {w}x{h} in "
                          f"{time.perf_counter() - t0:.0f} s")
            table = Table(title=f"yard, realistic sensor ({w}x{h}, {args.frames} frames, {args.points} points a "
                                "frame): errors in the observable directions")
            for col in ("trial", "planted", "prior deg", "prior mm", "rot err deg", "trans err mm", "offset err ms",
                        "clock-offset err ms", "registration err deg", "unobservable", "s"):
                table.add_column(col, justify="right")
            rows: dict[str, list[tuple[float, float, float]]] = {}
            base: list[float] = []
            for k in range(args.trials):
                tid = f"trial_{k:03d}"
                src = yard / "trials" / tid / "recording.h5"
                T_true = true_rig(src)
                reg_true = true_registration(src)
                with Recording(src) as rec:
                    clk = estimate_clock_offset(rec, params=ClockOffsetParams(points=args.points))
                base.append((clk.offset - OFFSET) * 1e3)
                for label, extra in (("sensor bias", None), ("+30 mm / 3 deg", (30.0, 3.0))):
                    coll = work / f"c{k}_{label[:3]}"
                    shutil.copytree(yard, coll, ignore=shutil.ignore_patterns("ground_truth", "annotations"))
                    if extra:
                        plant(coll / "trials" / tid / "recording.h5", *extra, seed=100 + k)
                    t1 = time.perf_counter()
                    cal = run_calibrate(coll, params=params, trials=[tid]).trials[0]
                    sec = time.perf_counter() - t1
                    rot, trans, off, r0, m0 = errors(cal, T_true, OFFSET)
                    rows.setdefault(label, []).append((rot, trans, off))
                    unobs = sum(not p["observable"] for p in cal.parameters)
                    table.add_row(tid, label, f"{r0:.3f}", f"{m0:.1f}", f"{rot:.3f}", f"{trans:.2f}", f"{off:+.2f}",
                                  f"{base[-1]:+.2f}", f"{registration_error(cal, reg_true):.3f}", str(unobs),
                                  f"{sec:.0f}")
                    shutil.rmtree(coll)
            console.print(table)
            summary = Table(title="summary over trials (goal: 0.05 deg, 1 mm, 2 ms)")
            for col in ("planted", "trials", "max rot err deg", "max trans err mm", "max |offset err| ms",
                        "estimate-clock-offset max |err| ms", "offset ratio (baseline / ours)", "trials within goal"):
                summary.add_column(col, justify="right")
            bmax = float(np.max(np.abs(base)))
            for label, vals in rows.items():
                a = np.array(vals)
                ok = sum(bool(np.nan_to_num(r, nan=0) <= 0.05 and np.nan_to_num(t, nan=0) <= 1.0 and abs(o) <= 2.0)
                         for r, t, o in vals)
                omax = float(np.max(np.abs(a[:, 2])))
                summary.add_row(label, str(len(a)), f"{np.nanmax(a[:, 0]):.3f}", f"{np.nanmax(a[:, 1]):.2f}",
                                f"{omax:.2f}", f"{bmax:.2f}", f"{bmax / max(omax, 1e-9):.1f}x", f"{ok}/{len(a)}")
            console.print(summary)

            arc = arc_collection(work / "arc", args.frames, h, w, args.seed)
            t1 = time.perf_counter()
            cal = run_calibrate(arc, params=params).trials[0]
            console.print(f"steady arc ({time.perf_counter() - t1:.0f} s): observable: "
                          + ", ".join(f"{p['name']}: {'yes' if p['observable'] else 'no'}" for p in cal.parameters))
            for d in cal.unobservable:
                console.print(f"  unobservable: {d}")

        for name, path, load, weak in (("7-Scenes", args.real, _import_7scenes, params.weak),
                                       ("DTTD", args.dttd, _import_dttd, DTTD_WEAK)):
            if path.is_dir():
                table, line = real_table(name, path, load, work, args.points, weak)
                console.print(table)
                console.print(line)
            else:
                console.print(f"real data not available: {path} is absent")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
