"""import-annotations: index PNGs, CVAT Segmentation mask 1.1, LabelMe polygons, class maps, frame matching."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from import_fixtures import H, W
from matplotlib.path import Path as MplPath
from PIL import Image
from test_import_rgbd import make_sevenscenes, make_tum

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.classes import default_ctem
from ctem.io.importers import import_rgbd
from ctem.io.importers.annotations import import_annotations
from ctem.io.importers.params import ImportRgbdParams
from ctem.io.labels import read_label
from ctem.io.layout import Collection

C = default_ctem()
SOIL, GRAVEL, ROCK, BACKGROUND = (C.id_of(n) for n in ("soil", "gravel", "rock", "background"))


@pytest.fixture()
def coll(tmp_path):
    """A collection with a 7-Scenes trial of source frames 10, 11, 12 (trial frames 0, 1, 2)."""
    root = tmp_path / "coll"
    import_rgbd(make_sevenscenes(tmp_path / "seq-01"), root, "k", params=ImportRgbdParams(format="7scenes"))
    return root


def _ann(coll, frame):
    return read_label(coll / "trials" / "k" / "annotations" / f"{frame:06d}.png", (H, W), C)


def _write_index(path, label):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(label.astype(np.uint8), mode="L").save(path)


def _mapping(path, **extra):
    obj = {"version": 1, "map": {"sand": "soil", "pebbles": "gravel", "big rock": "rock", "sky": "background",
                                 "unknown": None}}
    obj.update(extra)
    path.write_text(json.dumps(obj))
    return path


def test_index_pngs_with_collection_ids_matched_by_source_name(coll, tmp_path):
    rng = np.random.default_rng(0)
    src = tmp_path / "png"
    want = {}
    for frame, name in ((0, "frame-000010.png"), (2, "frame-000012.color.png")):  # with or without '.color'
        lab = rng.choice([SOIL, ROCK, 255], (H, W)).astype(np.uint8)
        _write_index(src / name, lab)
        want[frame] = lab
    assert import_annotations(src, coll, "k", "png") == [0, 2]
    for frame, lab in want.items():
        assert np.array_equal(_ann(coll, frame), lab)
    with pytest.raises(CtemError, match="already exists; pass --overwrite"):
        import_annotations(src, coll, "k", "png")
    bad = tmp_path / "bad"
    _write_index(bad / "frame-000011.png", np.full((H, W), 9, np.uint8))
    with pytest.raises(CtemError, match=r"frame-000011\.png: label values \[9\] are not in the class map"):
        import_annotations(bad, coll, "k", "png", overwrite=True)
    assert np.array_equal(_ann(coll, 0), want[0])  # the failed import changed nothing


def test_index_pngs_through_a_class_map(coll, tmp_path):
    src = tmp_path / "png"
    raw = np.zeros((H, W), np.uint8)
    raw[:, 8:] = 1
    raw[:, 16:] = 2
    raw[:, 24:] = 3
    raw[0] = 255  # unlabelled stays unlabelled
    _write_index(src / "000001.png", raw)  # a 6-digit frame index is a name too
    cmap = _mapping(tmp_path / "map.json", source_ids={"0": "sand", "1": "big rock", "2": "sky", "3": "unknown"})
    assert main(["-q", "import-annotations", str(src), str(coll), "--trial", "k", "--class-map", str(cmap)]) == 0
    lut = np.full(256, 255, np.uint8)
    lut[[0, 1, 2, 3]] = [SOIL, ROCK, BACKGROUND, 255]
    assert np.array_equal(_ann(coll, 1), lut[raw])
    raw[5, 5] = 6
    _write_index(src / "000001.png", raw)
    with pytest.raises(CtemError, match=r"000001\.png: mask values \[6\] have no name in field source_ids"):
        import_annotations(src, coll, "k", "png", class_map=cmap, overwrite=True)
    cmap2 = _mapping(tmp_path / "map2.json", source_ids={"0": "sand", "1": "lava"})
    with pytest.raises(CtemError, match=r"source_ids name\(s\) \['lava'\] that map does not send anywhere"):
        import_annotations(src, coll, "k", "png", class_map=cmap2, overwrite=True)
    cmap3 = tmp_path / "map3.json"
    cmap3.write_text(json.dumps({"version": 1, "map": {"sand": "beach"}}))
    with pytest.raises(CtemError, match=r"target class\(es\) \['beach'\] are not in the class map"):
        import_annotations(src, coll, "k", "png", class_map=cmap3, overwrite=True)


LABELMAP = """# label:color_rgb:parts:actions
background:0,0,0::
sand:250,50,83::
big rock:51,221,255::
pebbles:100,100,0::
"""
COLORS = {SOIL: (250, 50, 83), ROCK: (51, 221, 255), GRAVEL: (100, 100, 0), 255: (0, 0, 0)}


def _cvat_export(root, labels):
    (root / "SegmentationClass").mkdir(parents=True)
    (root / "labelmap.txt").write_text(LABELMAP)
    for name, lab in labels.items():
        rgb = np.zeros((H, W, 3), np.uint8)
        for cid, col in COLORS.items():
            rgb[lab == cid] = col
        Image.fromarray(rgb).save(root / "SegmentationClass" / f"{name}.png")
    return root


def test_cvat_segmentation_mask_export_folder_and_zip(coll, tmp_path):
    lab = np.full((H, W), 255, np.uint8)
    lab[4:12, 3:20] = SOIL
    lab[10:20, 15:30] = ROCK
    lab[20:, :5] = GRAVEL
    src = _cvat_export(tmp_path / "cvat", {"frame-000011.color": lab})
    cmap = _mapping(tmp_path / "map.json")
    assert import_annotations(src, coll, "k", "cvat", class_map=cmap) == [1]
    assert np.array_equal(_ann(coll, 1), lab)  # CVAT's background (0,0,0) is unlabelled
    zpath = tmp_path / "task_export.zip"
    with zipfile.ZipFile(zpath, "w") as z:
        for p in src.rglob("*"):
            z.write(p, p.relative_to(src))
    lab2 = lab.copy()
    assert import_annotations(zpath, coll, "k", "cvat", class_map=cmap, overwrite=True) == [1]
    assert np.array_equal(_ann(coll, 1), lab2)


def test_cvat_colour_not_in_labelmap_and_unmapped_names(coll, tmp_path):
    lab = np.full((H, W), SOIL, np.uint8)
    src = _cvat_export(tmp_path / "cvat", {"frame-000010.color": lab})
    img = np.asarray(Image.open(src / "SegmentationClass" / "frame-000010.color.png")).copy()
    img[7, 13] = (1, 2, 3)
    Image.fromarray(img).save(src / "SegmentationClass" / "frame-000010.color.png")
    cmap = _mapping(tmp_path / "map.json")
    with pytest.raises(CtemError, match=r"frame-000010\.color\.png: colour 1,2,3 at pixel \(x 13, y 7\) is not in "
                                        r".*labelmap\.txt"):
        import_annotations(src, coll, "k", "cvat", class_map=cmap)
    assert not (coll / "trials" / "k" / "annotations").exists()
    (src / "labelmap.txt").write_text(LABELMAP + "lava:9,9,9::\n")
    with pytest.raises(CtemError, match=r"labelmap\.txt: class 'lava' is not in the class map"):
        import_annotations(src, coll, "k", "cvat", class_map=cmap)
    with pytest.raises(CtemError, match=r"class 'sand' is not a class of the collection.*--class-map"):
        import_annotations(src, coll, "k", "cvat")
    (src / "labelmap.txt").write_text("sand:300,0,0::\n")
    with pytest.raises(CtemError, match=r"labelmap\.txt, line 1: colour '300,0,0' is not r,g,b in 0-255"):
        import_annotations(src, coll, "k", "cvat", class_map=cmap)


def test_labelme_polygons_rectangles_circles_drawn_in_order(coll, tmp_path):
    tri = [[2.0, 2.0], [28.0, 4.0], [6.0, 21.0]]
    shapes = [
        {"label": "sand", "points": tri, "shape_type": "polygon"},
        {"label": "big rock", "points": [[20, 10], [26, 18]], "shape_type": "rectangle"},  # over the sand
        {"label": "pebbles", "points": [[27, 20], [27, 22]], "shape_type": "circle"},
        {"label": "sky", "points": [[0, 0], [5, 5]], "shape_type": "line"},  # no area: skipped
    ]
    src = tmp_path / "labelme"
    src.mkdir()
    (src / "frame-000012.json").write_text(json.dumps({"version": "5.4.1", "shapes": shapes, "imagePath":
                                                       "frame-000012.color.png", "imageHeight": H, "imageWidth": W}))
    assert import_annotations(src, coll, "k", "labelme", class_map=_mapping(tmp_path / "m.json")) == [2]
    got = _ann(coll, 2)
    v, u = np.mgrid[0:H, 0:W]
    centres = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    inside = MplPath(tri).contains_points(centres, radius=-0.75).reshape(H, W)  # clearly inside
    near = MplPath(tri).contains_points(centres, radius=1.5).reshape(H, W)  # inside or within ~1 px
    rect = (u >= 20) & (u <= 26) & (v >= 10) & (v <= 18)
    r = np.hypot(u - 27, v - 20)
    assert np.all(got[rect & (r > 2.5)] == ROCK)
    assert np.all(got[inside & ~rect] == SOIL)
    assert np.all(got[~near & ~rect & (r > 2.5)] == 255)
    assert np.all(got[r <= 1.0] == GRAVEL)  # the circle, drawn last, lies over the rectangle's corner
    bad = dict(shapes=[{"label": "sand", "points": [[0, 0], [1, 1]], "shape_type": "polygon"}])
    (src / "frame-000012.json").write_text(json.dumps(bad))
    with pytest.raises(CtemError, match=r"frame-000012\.json: shapes\[0\]: a polygon needs at least 3 points"):
        import_annotations(src, coll, "k", "labelme", class_map=_mapping(tmp_path / "m.json"), overwrite=True)
    (src / "frame-000012.json").write_text(json.dumps({"shapes": [], "imageHeight": H + 1, "imageWidth": W}))
    with pytest.raises(CtemError, match="does not match the frame size"):
        import_annotations(src, coll, "k", "labelme", overwrite=True)


def test_matching_by_stamp_and_unmatched_files(tmp_path):
    root = tmp_path / "coll"
    import_rgbd(make_tum(tmp_path / "rgbd_dataset_freiburg2_x"), root, "t", params=ImportRgbdParams(format="tum"))
    src = tmp_path / "png"
    lab = np.full((H, W), GRAVEL, np.uint8)
    _write_index(src / "100.201500.png", lab)  # 1.5 ms after frame 2
    assert import_annotations(src, root, "t", "png", match="stamp") == [2]
    assert np.array_equal(read_label(root / "trials" / "t" / "annotations" / "000002.png"), lab)
    _write_index(src / "100.250000.png", lab)
    with pytest.raises(CtemError, match=r"100\.250000\.png: stamp 100\.250000 is 0\.0500 s from the nearest frame"):
        import_annotations(src, root, "t", "png", match="stamp", overwrite=True)
    with pytest.raises(CtemError, match=r"100\.201500\.png: matches no frame of trial t by name"):
        import_annotations(src, root, "t", "png", overwrite=True)
    by_name = tmp_path / "by_name"
    _write_index(by_name / "100.300000.png", lab)  # the source colour image's name
    assert import_annotations(by_name, root, "t", "png", overwrite=True) == [3]
    (src / "100.250000.png").unlink()
    _write_index(src / "100.202000.png", lab)
    with pytest.raises(CtemError, match="frame 2 is already annotated by"):
        import_annotations(src, root, "t", "png", match="stamp", max_dt=0.01, overwrite=True)
    assert Collection.open(root).trial("t").frames_in("annotations") == [3]


def test_labelme_points_must_be_finite_and_in_the_image(coll, tmp_path):
    src = tmp_path / "labelme"
    src.mkdir()
    cmap = _mapping(tmp_path / "m.json")
    good = {"label": "sand", "points": [[1, 1], [10, 1], [5, 9]], "shape_type": "polygon"}
    for bad, msg in (([[1, 1], [float("nan"), 2], [5, 9]], r"shapes\[1\]: field points\[1\] = \[nan, 2.0\] is not "
                                                            "finite"),
                     ([[1, 1], [10, 1], [5, H + 3]], rf"shapes\[1\]: field points\[2\] = \[5, {H + 3}\] lies outside "
                                                     rf"the {W}x{H} image")):
        shapes = [good, {"label": "sand", "points": bad, "shape_type": "polygon"}]
        (src / "frame-000010.json").write_text(json.dumps({"shapes": shapes, "imageHeight": H, "imageWidth": W}))
        with pytest.raises(CtemError, match=r"frame-000010\.json: " + msg):
            import_annotations(src, coll, "k", "labelme", class_map=cmap)
        assert not (coll / "trials" / "k" / "annotations").exists()
    shapes = [good, {"label": "__ignore__", "points": [[3, 2], [6, 2], [5, 5]], "shape_type": "polygon"}]
    (src / "frame-000010.json").write_text(json.dumps({"shapes": shapes, "imageHeight": H, "imageWidth": W}))
    assert import_annotations(src, coll, "k", "labelme", class_map=cmap) == [0]
    got = _ann(coll, 0)
    assert got[2, 8] == SOIL and got[3, 5] == 255  # __ignore__ (labelme's "no class") drawn over the sand
    prov = json.loads((coll / "trials" / "k" / "annotations" / "annotations.json").read_text())
    assert prov["frames"][0]["tool"] == "labelme" and prov["frames"][0]["task_id"] is None


def test_import_without_a_task_or_trial_and_bad_max_dt(coll, tmp_path, capsys):
    src = tmp_path / "png"
    _write_index(src / "000001.png", np.full((H, W), SOIL, np.uint8))
    with pytest.raises(CtemError, match=r"png: no task\.json"):
        import_annotations(src, coll)
    assert main(["-q", "import-annotations", str(src), str(coll), "--trial", "k", "--match", "stamp",
                 "--max-dt", "nan"]) == 1
    assert "--max-dt must be a finite number > 0" in capsys.readouterr().err
