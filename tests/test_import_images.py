"""import-images: labelled image sets without depth as image-only trials, with tiling."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.classes import default_ctem
from ctem.io.importers.annotations import import_annotations
from ctem.io.importers.images import crop, import_images, tile_origins
from ctem.io.importers.params import ImportImagesParams
from ctem.io.labels import read_label, read_rgb
from ctem.io.layout import Collection
from ctem.io.schema import read_json

C = default_ctem()
MAP = {"version": 1, "source_ids": {"0": "sand", "1": "boulder", "2": "sky", "7": "unknown"},
       "map": {"sand": "soil", "boulder": "rock", "sky": "background", "unknown": None}}
LUT = np.full(256, 255, np.uint8)
LUT[[0, 1, 2]] = [C.id_of("soil"), C.id_of("rock"), C.id_of("background")]


def make_set(root, sizes=(("a", 50, 70), ("b", 20, 20), ("c", 30, 40))):
    rng = np.random.default_rng(0)
    out = {}
    for name, h, w in sizes:
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        lab = rng.choice([0, 1, 2, 7, 255], (h, w)).astype(np.uint8)
        (root / "images").mkdir(parents=True, exist_ok=True)
        (root / "labels").mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(root / "images" / f"{name}.png")
        Image.fromarray(lab, mode="L").save(root / "labels" / f"{name}.png")
        out[name] = (img, lab)
    (root.parent / "map.json").write_text(json.dumps(MAP))
    return out


def test_image_set_untiled_is_an_image_only_trial(tmp_path):
    src = tmp_path / "my set"
    data = make_set(src)
    out = import_images(src, tmp_path / "coll", class_map=tmp_path / "map.json").path
    assert out.name == "my_set"  # the trial id comes from the folder name
    trial = Collection.open(tmp_path / "coll").trial("my_set")
    assert trial.image_only and trial.frames_in("annotations") == [0, 1, 2]
    for k, name in enumerate(sorted(data)):
        img, lab = data[name]
        assert np.array_equal(read_rgb(trial.frame_path("images", k)), img)
        assert np.array_equal(read_label(trial.frame_path("annotations", k), lab.shape, C), LUT[lab])
    manifest = read_json(trial.dir / "import.json", "import")
    assert manifest["kind"] == "images" and manifest["frames"][1]["color"] == "images/b.png"
    assert manifest["frames"][1]["tile"] is None


def test_tiles_cover_every_pixel_and_pad_small_images(tmp_path):
    assert tile_origins(70, 32) == [0, 19, 38] and tile_origins(50, 32) == [0, 18] and tile_origins(20, 32) == [0]
    src = tmp_path / "set"
    data = make_set(src)
    assert main(["-q", "import-images", str(src), str(tmp_path / "coll"), "--trial", "t", "--tile", "32x32",
                 "--class-map", str(tmp_path / "map.json")]) == 0
    trial = Collection.open(tmp_path / "coll").trial("t")
    manifest = read_json(trial.dir / "import.json", "import")
    assert len(manifest["frames"]) == 6 + 1 + 2  # a: 2 x 3 crops, b: 1 (padded), c: 1 x 2
    covered = np.zeros((50, 70), int)
    for f in manifest["frames"]:
        name = f["color"].split("/")[1][:-4]
        x, y, w, h = f["tile"]
        img, lab = data[name]
        got = read_rgb(trial.frame_path("images", f["frame"]))
        assert got.shape == (32, 32, 3)
        assert np.array_equal(got, crop(img, x, y, 32, 32, 0))
        want = np.full((32, 32), 255, np.uint8)
        part = LUT[lab[y : y + 32, x : x + 32]]
        want[: part.shape[0], : part.shape[1]] = part
        assert np.array_equal(read_label(trial.frame_path("annotations", f["frame"])), want)
        if name == "a":
            covered[y : y + 32, x : x + 32] += 1
    assert covered.min() >= 1  # no pixel of the source is lost


def test_unlabelled_crops_are_left_out_and_bad_input(tmp_path):
    src = tmp_path / "set"
    make_set(src, sizes=(("a", 40, 64),))
    lab = np.full((40, 64), 255, np.uint8)
    lab[:, :20] = 0
    Image.fromarray(lab, mode="L").save(src / "labels" / "a.png")
    out = import_images(src, tmp_path / "coll", "t", params=ImportImagesParams(tile=(32, 32), min_labelled=0.1),
                        class_map=tmp_path / "map.json").path
    manifest = read_json(out / "import.json", "import")
    assert [f["tile"][0] for f in manifest["frames"]] == [0, 0]  # the right-hand crops have no labels
    assert len(manifest["dropped"]) == 2
    # index masks with foreign ids need the class map
    Image.fromarray(np.full((40, 64), 7, np.uint8), mode="L").save(src / "labels" / "a.png")
    with pytest.raises(CtemError, match=r"a\.png: label values \[7\] are not in the class map"):
        import_images(src, tmp_path / "coll", "u")
    (src / "labels" / "a.png").unlink()
    with pytest.raises(CtemError, match=r"labels/a\.png: file not found \(mask of .*a\.png"):
        import_images(src, tmp_path / "coll", "u", class_map=tmp_path / "map.json")
    Image.fromarray(np.zeros((40, 63), np.uint8), mode="L").save(src / "labels" / "a.png")
    with pytest.raises(CtemError, match=r"a\.png: mask is 63x40 \(WxH\) but its image .* is 64x40"):
        import_images(src, tmp_path / "coll", "u", class_map=tmp_path / "map.json")
    assert Collection.open(tmp_path / "coll").trial_ids() == ["t"]
    assert main(["-q", "import-images", str(src), str(tmp_path / "coll"), "--tile", "big"]) == 1


def test_annotations_reimported_into_an_image_only_trial_must_cover_every_frame(tmp_path):
    src = tmp_path / "set"
    data = make_set(src)
    import_images(src, tmp_path / "coll", "t", class_map=tmp_path / "map.json")
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    new = {n: np.full(lab.shape, C.id_of("gravel"), np.uint8) for n, (_, lab) in data.items()}
    Image.fromarray(new["c"], mode="L").save(fresh / "c.png")
    with pytest.raises(CtemError, match="image-only trial, where every frame is labelled; the import lacks 2 of its 3"):
        import_annotations(fresh, tmp_path / "coll", "t", "png", overwrite=True)
    ann = tmp_path / "coll" / "trials" / "t" / "annotations"
    assert np.array_equal(read_label(ann / "000002.png"), LUT[data["c"][1]])  # unchanged
    for n in ("a", "b"):
        Image.fromarray(new[n], mode="L").save(fresh / f"{n}.png")
    assert import_annotations(fresh, tmp_path / "coll", "t", "png", overwrite=True) == [0, 1, 2]
    assert np.array_equal(read_label(ann / "000002.png"), new["c"])  # matched by the source image names
