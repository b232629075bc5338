"""import-rgbd: TUM RGB-D, 7-Scenes and generic folders (Motive / plain pose CSV, calibration file)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from import_fixtures import H, W, color_of, depth_of, pose_at, write_color, write_depth
from scipy.spatial.transform import Rotation

from ctem.cli import main
from ctem.errors import CtemError
from ctem.geometry.se3 import from_quat_trans, make
from ctem.io.classes import ClassInfo, ClassMap, default_ctem
from ctem.io.importers import import_rgbd
from ctem.io.importers.calibration import Calibration
from ctem.io.importers.params import ImportRgbdParams
from ctem.io.importers.stamps import associate, stamp_from_name
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import read_json

# --- TUM ------------------------------------------------------------------------------------------------


def make_tum(root, n=5, extra_color=False):
    """A TUM sequence: colour at 100 + 0.1 k, depth 4-6 ms off, ground truth at 100 Hz covering it."""
    root.mkdir(parents=True)
    c_lines, d_lines = ["# colour images", "# timestamp filename"], ["# depth"]
    offsets = [0.004, -0.006, 0.003, -0.002, 0.005, 0.001]
    for k in range(n):
        tc = 100.0 + 0.1 * k
        td = tc + offsets[k % len(offsets)]
        write_color(root / "rgb" / f"{tc:.6f}.png", color_of(k))
        write_depth(root / "depth" / f"{td:.6f}.png", depth_of(k, base=5000))
        c_lines.append(f"{tc:.6f} rgb/{tc:.6f}.png")
        d_lines.append(f"{td:.6f} depth/{td:.6f}.png")
    # a depth image in between: nearer to no colour frame than the right ones
    write_depth(root / "depth" / "100.150000.png", depth_of(99, base=5000))
    d_lines.append("100.150000 depth/100.150000.png")
    if extra_color:
        tc = 100.0 + 0.1 * n + 0.05
        write_color(root / "rgb" / f"{tc:.6f}.png", color_of(n))
        c_lines.append(f"{tc:.6f} rgb/{tc:.6f}.png")
    (root / "rgb.txt").write_text("\n".join(c_lines) + "\n")
    (root / "depth.txt").write_text("\n".join(d_lines) + "\n")
    t = np.round(np.arange(99.9, 100.0 + 0.1 * n + 0.2, 0.01), 6)
    gt = pose_at(t - 100.0)
    rows = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    rows += [f"{ti:.6f} " + " ".join(f"{v:.9f}" for v in g) for ti, g in zip(t, gt, strict=True)]
    (root / "groundtruth.txt").write_text("\n".join(rows) + "\n")
    return root


def test_tum_frames_depth_association_intrinsics_and_poses(tmp_path):
    src = make_tum(tmp_path / "rgbd_dataset_freiburg1_xyz")
    out = import_rgbd(src, tmp_path / "coll", "tum1", params=ImportRgbdParams(format="tum")).path
    with Recording(out / "recording.h5") as rec:
        assert rec.num_frames == 5
        np.testing.assert_allclose(rec.stamps, 100.0 + 0.1 * np.arange(5), atol=1e-9)
        for k in range(5):
            assert np.array_equal(rec.color(k), color_of(k))
            assert np.array_equal(rec.depth_raw(k), depth_of(k, base=5000))  # the nearest depth, not 100.15
        assert rec.depth_scale == 5000.0
        assert rec.depth(1)[1, 1] == pytest.approx(5001 / 5000)
        np.testing.assert_allclose(rec.info.K, [[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]])
        assert np.array_equal(rec.info.T_body_camera, np.eye(4))
        # frame stamps fall on ground-truth rows: the camera pose is that row exactly
        np.testing.assert_allclose(rec.camera_poses(), from_quat_trans(pose_at(0.1 * np.arange(5))), atol=1e-7)
    manifest = read_json(out / "import.json", "import")
    assert manifest["format"] == "tum" and manifest["frames"][2]["color"] == "rgb/100.200000.png"
    assert manifest["frames"][2]["depth"] == "depth/100.203000.png"
    assert Collection.open(tmp_path / "coll").classes == default_ctem()


def test_tum_unmatched_colour_frame_is_an_error_naming_its_line_unless_skipped(tmp_path):
    src = make_tum(tmp_path / "seq", extra_color=True)
    with pytest.raises(CtemError, match=r"rgb\.txt, line 8: colour frame rgb/100\.550000\.png .* no depth"):
        import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="tum"))
    assert not (tmp_path / "coll").exists()  # nothing half-written
    out = import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="tum", skip_unmatched=True)).path
    manifest = read_json(out / "import.json", "import")
    assert len(manifest["frames"]) == 5
    assert manifest["dropped"] == [{"name": "rgb/100.550000.png", "reason": "no depth within 0.02 s"}]


def test_tum_bad_input(tmp_path):
    src = make_tum(tmp_path / "seq")
    (src / "rgb" / "100.200000.png").unlink()
    with pytest.raises(CtemError, match=r"100\.200000\.png: file not found"):
        import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="tum"))
    assert not (tmp_path / "coll").exists()

    src = make_tum(tmp_path / "seq2")
    write_depth(src / "depth" / "100.203000.png", np.zeros((H + 2, W), np.uint16))
    with pytest.raises(CtemError, match=r"100\.203000\.png: depth is 32x26 .* colour image .* is 32x24"):
        import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="tum"))

    src = make_tum(tmp_path / "seq3")
    lines = (src / "groundtruth.txt").read_text().splitlines()
    lines[5] = lines[5].replace(" ", " x", 1)
    (src / "groundtruth.txt").write_text("\n".join(lines))
    with pytest.raises(CtemError, match=r"groundtruth\.txt, line 6: a field is not a number"):
        import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="tum"))

    assert main(["-q", "import-rgbd", str(src), str(tmp_path / "coll"), "--trial", "t", "--format", "tum"]) == 1
    assert main(["-q", "import-rgbd", str(src), str(tmp_path / "coll"), "--trial", "t", "--format", "tum",
                 "--rate", "30"]) == 1  # an option the format does not take
    assert not (tmp_path / "coll").exists()


def test_frames_without_poses_are_left_out_and_listed(tmp_path):
    src = make_tum(tmp_path / "seq")
    gt = (src / "groundtruth.txt").read_text().splitlines()
    keep = [ln for ln in gt if ln.startswith("#") or float(ln.split()[0]) <= 100.25]
    (src / "groundtruth.txt").write_text("\n".join(keep) + "\n")
    # 2 of 5 frames lost is more than the default max_lost (20 %: an error, tests/test_import_real_poses.py)
    out = import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="tum", max_lost=0.5)).path
    with Recording(out / "recording.h5") as rec:
        assert rec.num_frames == 3
        assert np.array_equal(rec.color(2), color_of(2))
    dropped = read_json(out / "import.json", "import")["dropped"]
    assert [d["name"] for d in dropped] == ["rgb/100.300000.png", "rgb/100.400000.png"]


def test_new_collection_classes_existing_collection_and_overwrite(tmp_path):
    src = make_tum(tmp_path / "seq")
    mine = ClassMap((ClassInfo(0, "sand", (1, 2, 3)), ClassInfo(1, "stone", (4, 5, 6))), name="mine")
    mine.save(tmp_path / "classes.json")
    coll = tmp_path / "coll"
    assert main(["-q", "import-rgbd", str(src), str(coll), "--trial", "a", "--format", "tum",
                 "--classes", str(tmp_path / "classes.json")]) == 0
    assert Collection.open(coll).classes == mine
    # a second trial joins the collection and keeps its class map; a different --classes is refused
    import_rgbd(src, coll, "b", params=ImportRgbdParams(format="tum"))
    default_ctem().save(tmp_path / "other.json")
    with pytest.raises(CtemError, match="differs from --classes"):
        import_rgbd(src, coll, "c", params=ImportRgbdParams(format="tum"), classes=tmp_path / "other.json")
    with pytest.raises(CtemError, match="already exists; pass --overwrite"):
        import_rgbd(src, coll, "a", params=ImportRgbdParams(format="tum"))
    (coll / "trials" / "a" / "annotations").mkdir()
    import_rgbd(src, coll, "a", params=ImportRgbdParams(format="tum"), overwrite=True)
    assert not (coll / "trials" / "a" / "annotations").exists()  # the old trial is replaced whole
    assert Collection.open(coll).trial_ids() == ["a", "b"]
    with pytest.raises(CtemError, match="trial id"):
        import_rgbd(src, coll, "bad id", params=ImportRgbdParams(format="tum"))


def test_association_rule_and_stamps_in_names():
    a = np.array([1.00, 1.10, 1.20])
    b = np.array([1.005, 1.104, 1.106, 1.50])
    assert associate(a, b, 0.02).tolist() == [0, 1, -1]  # each depth once, nearest first
    assert associate(a, np.array([1.101]), 0.02).tolist() == [-1, 0, -1]
    assert stamp_from_name("1305031102.175304") == pytest.approx(1305031102.175304)
    assert stamp_from_name("depth_1690000000123456789", "ns") == pytest.approx(1690000000.123456789, abs=1e-7)
    assert stamp_from_name("frame_12_1500", "ms") == 1.5
    with pytest.raises(CtemError, match="no time stamp"):
        stamp_from_name("color")


# --- 7-Scenes -----------------------------------------------------------------------------------------------


def make_sevenscenes(root, numbers=(10, 11, 12), intrinsics=True):
    root.mkdir(parents=True)
    for k, n in enumerate(numbers):
        write_color(root / f"frame-{n:06d}.color.png", color_of(k))
        d = depth_of(k)
        d[1, 1] = 65535
        write_depth(root / f"frame-{n:06d}.depth.png", d)
        T = from_quat_trans(pose_at(np.array([0.5 * k]))[0])
        T[:3, :3] *= 1.0 + 1e-7  # tracking output is not exactly orthonormal
        (root / f"frame-{n:06d}.pose.txt").write_text(
            "\n".join("\t".join(f"{v:.7e}" for v in row) for row in T) + "\n")
    if intrinsics:
        (root / "camera-intrinsics.txt").write_text("500 0 16\n0 510 12\n0 0 1\n")
    return root


def test_sevenscenes_stamps_poses_invalid_depth_and_intrinsics(tmp_path):
    src = make_sevenscenes(tmp_path / "seq-01")
    out = import_rgbd(src, tmp_path / "coll", "s", params=ImportRgbdParams(format="7scenes", rate=10.0)).path
    with Recording(out / "recording.h5") as rec:
        np.testing.assert_allclose(rec.stamps, [1.0, 1.1, 1.2])
        np.testing.assert_allclose(rec.camera_poses(), from_quat_trans(pose_at(np.array([0.0, 0.5, 1.0]))),
                                   atol=1e-6)
        assert rec.depth_raw(0)[1, 1] == 0 and rec.depth_raw(0)[2, 2] == 1000  # 65535 = invalid
        np.testing.assert_allclose(rec.info.K, [[500, 0, 16], [0, 510, 12], [0, 0, 1]])
        assert rec.depth_scale == 1000.0
    src2 = make_sevenscenes(tmp_path / "seq-02", intrinsics=False)
    out2 = import_rgbd(src2, tmp_path / "coll", "s2", params=ImportRgbdParams(format="7scenes")).path
    with Recording(out2 / "recording.h5") as rec:
        np.testing.assert_allclose(rec.info.K, [[585, 0, 320], [0, 585, 240], [0, 0, 1]])
        np.testing.assert_allclose(np.diff(rec.stamps), 1 / 30)
    (src2 / "frame-000011.depth.png").unlink()
    with pytest.raises(CtemError, match=r"frame-000011\.depth\.png: file not found"):
        import_rgbd(src2, tmp_path / "coll", "s3", params=ImportRgbdParams(format="7scenes"))
    (src / "frame-000012.pose.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    with pytest.raises(CtemError, match=r"frame-000012\.pose\.txt: expected a 4x4 matrix"):
        import_rgbd(src, tmp_path / "coll", "s4", params=ImportRgbdParams(format="7scenes"))


# --- generic folder -------------------------------------------------------------------------------------


def motive_csv(path, t, poses_mm, other=None, units="Millimeters", missing_row=None):
    """An OptiTrack Motive 1.23 export with rigid body 'rover' (and optionally a second body 'mast')."""
    bodies = [("rover", poses_mm)] + ([("mast", other)] if other is not None else [])
    head = ("Format Version,1.23,Take Name,Take 2024-05-04 02.11.56 PM,Take Notes,,Capture Frame Rate,120.000000,"
            f"Export Frame Rate,120.000000,Rotation Type,Quaternion,Length Units,{units},Coordinate Space,Global")
    types, names, ids, comps, axes = [",Type"], [",Name"], [",ID"], [","], ["Frame,Time (Seconds)"]
    for b, (name, _) in enumerate(bodies):
        types += ["Rigid Body"] * 8
        names += [name] * 8
        ids += [str(b + 1)] * 8
        comps += ["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error"]
        axes += ["X", "Y", "Z", "W", "X", "Y", "Z", ""]
    lines = [head, "", ",".join(types), ",".join(names), ",".join(ids), ",".join(comps), ",".join(axes)]
    for i, ti in enumerate(t):
        cells = [str(i), f"{ti:.6f}"]
        for _, p in bodies:
            if i == missing_row:
                cells += [""] * 8
            else:
                cells += [f"{v:.8f}" for v in (*p[i, 3:7], *p[i, :3])] + ["0.0002"]
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")


def make_folder(root, n=4, stamp_unit="ns"):
    root.mkdir(parents=True)
    for k in range(n):
        t = 10.0 + 0.2 * k
        ns = int(round(t * 1e9))
        name = str(ns) if stamp_unit == "ns" else f"{t:.6f}"
        write_color(root / "color" / f"color_{name}.png", color_of(k))
        write_depth(root / "depth" / f"depth_{name}.png", depth_of(k))
    T_bc = make(Rotation.from_euler("x", -100, degrees=True).as_matrix(), [0.1, 0.0, 0.8])
    Calibration(K=np.array([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]]), depth_scale=1000.0, width=W, height=H,
                T_body_camera=T_bc, clock_offset=0.5).save(root / "calibration.json")
    return root, T_bc


def test_folder_with_motive_export_in_millimetres_and_two_bodies(tmp_path):
    src, T_bc = make_folder(tmp_path / "rig")
    t = np.round(np.arange(10.0, 11.7, 1 / 120), 6)  # mocap clock: camera + 0.5 s
    truth = pose_at(t - 10.0)
    mm = truth.copy()
    mm[:, :3] *= 1000.0
    motive_csv(src / "mocap.csv", t, mm, other=mm[::-1].copy(), missing_row=7)
    with pytest.raises(CtemError, match="several rigid bodies .*rigid_body"):
        import_rgbd(src, tmp_path / "coll", "f", params=ImportRgbdParams(format="folder", stamp_unit="ns"))
    params = ImportRgbdParams(format="folder", stamp_unit="ns", rigid_body="rover")
    out = import_rgbd(src, tmp_path / "coll", "f", params=params).path
    with Recording(out / "recording.h5") as rec:
        np.testing.assert_allclose(rec.stamps, 10.0 + 0.2 * np.arange(4), atol=1e-9)
        assert len(rec.mocap_stamps) == len(t) - 1  # the untracked row is skipped
        np.testing.assert_allclose(rec.mocap_poses[:, :3], np.delete(truth, 7, 0)[:, :3], atol=1e-8)  # metres
        assert rec.info.clock_offset == 0.5
        np.testing.assert_allclose(rec.info.T_body_camera, T_bc)
        # camera stamp t -> mocap t + 0.5 -> body pose at (t + 0.5 - 10), then the mast transform
        want = from_quat_trans(pose_at(0.5 + 0.2 * np.arange(4))) @ T_bc
        np.testing.assert_allclose(rec.camera_poses(), want, atol=1e-4)
        assert np.array_equal(rec.depth_raw(3), depth_of(3))
    assert read_json(out / "import.json", "import")["frames"][0]["color"] == "color/color_10000000000.png"


def test_folder_with_plain_csv_frames_csv_and_bad_rows(tmp_path):
    src, T_bc = make_folder(tmp_path / "rig", stamp_unit="s")
    t = np.round(np.arange(10.0, 11.7, 0.01), 6)
    truth = pose_at(t - 10.0)
    cols = ["qw", "stamp", "tx", "ty", "tz", "qx", "qy", "qz"]  # any column order, by the header
    order = [6, -1, 0, 1, 2, 3, 4, 5]
    rows = [",".join(cols)] + [",".join(f"{(ti if k < 0 else p[k]):.9f}" for k in order)
                               for ti, p in zip(t, truth, strict=True)]
    (src / "mocap.csv").write_text("\n".join(rows) + "\n")
    names = [f"{10.0 + 0.2 * k:.6f}.png" for k in (0, 2)]
    (src / "frames.csv").write_text("stamp,color,depth\n" + "\n".join(
        f"{10.05 + 0.4 * i:.2f},color/color_{n},depth/depth_{n}" for i, n in enumerate(names)) + "\n")
    out = import_rgbd(src, tmp_path / "coll", "p", params=ImportRgbdParams(format="folder")).path
    with Recording(out / "recording.h5") as rec:
        np.testing.assert_allclose(rec.stamps, [10.05, 10.45])  # frames.csv stamps win over the names
        assert np.array_equal(rec.color(1), color_of(2))
        np.testing.assert_allclose(rec.mocap_poses, truth, atol=1e-8)
    (src / "frames.csv").unlink()
    rows[40] = rows[40].replace(rows[40].split(",")[3], "abc")
    (src / "mocap.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(CtemError, match=r"mocap\.csv, line 41: field 4 \('abc'\) is not a number"):
        import_rgbd(src, tmp_path / "coll", "q", params=ImportRgbdParams(format="folder"))
    rows[40] = ",".join(rows[40].split(",")[:5])
    (src / "mocap.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(CtemError, match=r"mocap\.csv, line 41: expected 8 fields, got 5"):
        import_rgbd(src, tmp_path / "coll", "q", params=ImportRgbdParams(format="folder"))
    motive_csv(src / "mocap.csv", t, truth, units="Furlongs")
    with pytest.raises(CtemError, match="unknown Length Units 'Furlongs'"):
        import_rgbd(src, tmp_path / "coll", "q", params=ImportRgbdParams(format="folder"))
    (src / "calibration.json").write_text(json.dumps({"version": 1, "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}))
    with pytest.raises(CtemError, match="depth_scale"):
        import_rgbd(src, tmp_path / "coll", "q", params=ImportRgbdParams(format="folder"))
    assert Collection.open(tmp_path / "coll").trial_ids() == ["p"]


def test_formats_are_a_registry_and_the_params_name_what_is_wrong(tmp_path, capsys):
    from ctem.io.importers import reader, register_reader, rgbd_formats
    from ctem.stage import ParamError

    assert rgbd_formats() == ["tum", "7scenes", "folder", "rosbag"]
    assert reader("7scenes").__name__ == "read_sevenscenes"
    with pytest.raises(ValueError, match="registered twice"):
        register_reader("tum")(lambda src: None)
    with pytest.raises(ParamError, match="^rate is not an option of format tum"):
        ImportRgbdParams(format="tum", rate=30.0)
    with pytest.raises(ParamError, match="^format must be one of tum, 7scenes, folder, rosbag, got 'kinect'$"):
        ImportRgbdParams(format="kinect")
    with pytest.raises(ParamError, match="^max_dt must be > 0, got -1$"):
        ImportRgbdParams(format="tum", max_dt=-1.0)
    assert ImportRgbdParams(format="folder", stamp_unit="ns").reader_options() == {"stamp_unit": "ns"}
    src = make_tum(tmp_path / "rgbd_dataset_freiburg1_x")
    assert main(["-q", "import-rgbd", str(src), str(tmp_path / "coll"), "--trial", "t", "--format", "tum",
                 "--max-dt", "nan"]) == 1
    assert "error: --max-dt must be a finite number, got nan" in capsys.readouterr().err
    assert not (tmp_path / "coll").exists()
