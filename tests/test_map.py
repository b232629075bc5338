"""ctem map (issue 33): a tiny synthetic yard fused into a terrain map, checked against the yard's own terrain
(class and height per position), an independent count of observations, the eq. 7-9 mixture computed directly
for one cell, Open3D reading the PLY, same bytes twice (and with 2 workers), the schemas and the bad inputs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import open3d as o3d
import pytest
from conftest import synth_yard, tree

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.labels import write_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.mapping import MapParams, read_map, run_map
from ctem.properties.table import ClassProperties, PropertyTable, save_properties
from ctem.synth.generate import make_trial

YARD = ("--trials", "2", "--frames", "10", "--height", "64", "--width", "96", "--seed", "3", "--key-every", "4",
        "--sensor", "ideal")
"""Two trials of 10 frames at 64x96 with the ideal sensor: the map's own error, not the sensor's."""
TRIAL = "trial_000"


@pytest.fixture(scope="module")
def yard(tmp_path_factory) -> Path:
    return synth_yard(tmp_path_factory.mktemp("map_yard") / "coll", *YARD)


@pytest.fixture(scope="module")
def gt_map(yard, tmp_path_factory) -> Path:
    """The ground-truth map of both trials (default parameters, no pictures)."""
    out = tmp_path_factory.mktemp("map_out") / "maps"
    assert main(["-q", "map", str(yard), str(out), "--source", "ground_truth", "--no-pictures"]) == 0
    return out


def yard_truth(coll: Path, trial: str, attrs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(class, top-surface height) of the yard at every cell centre: the yard rebuilt from the recording's seed,
    its class per position, and a vertical ray from above for the height (rocks included)."""
    t = Collection.open(coll).trial(trial)
    with Recording(t.recording_path) as rec:
        src = json.loads(rec.attrs["root"]["source"])
        n, (H, W) = rec.num_frames, rec.shape
    synth = make_trial(src["seed"], src["trial_index"], n, H, W, Collection.open(coll).classes,
                       src["true_clock_offset"], src.get("sensor", "ideal"))
    rows, cols = attrs["shape"]
    c = attrs["cell"]
    x0, y0 = attrs["origin"]
    xs, ys = np.meshgrid(x0 + (np.arange(cols) + 0.5) * c, y0 + (np.arange(rows) + 0.5) * c)
    xy = np.stack([xs.ravel(), ys.ravel()], 1)
    cls = synth.yard.class_at(xy).reshape(rows, cols)
    rays = np.concatenate([xy, np.full((len(xy), 1), 3.0), np.tile([0.0, 0.0, -1.0], (len(xy), 1))], 1)
    hit = synth.yard.scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    return cls, (3.0 - hit["t_hit"].numpy()).reshape(rows, cols)


def test_map_matches_the_yards_terrain(yard, gt_map):
    attrs, g = read_map(gt_map / TRIAL / "map.h5")
    assert attrs["ground"] == "world" and attrs["frame"] == "map" and attrs["cell"] == 0.02
    truth, height = yard_truth(yard, TRIAL, attrs)
    seen = (g["frames"] >= 3) & (g["class"] != 255)
    assert seen.sum() > 3000
    accuracy = (g["class"][seen] == truth[seen]).mean()
    assert accuracy >= 0.98, accuracy
    # every class of the yard shows in the map, where the yard has it
    assert set(np.unique(g["class"][seen])) == set(np.unique(truth[seen]))
    terrain = seen & np.isin(truth, [0, 1, 2, 3])  # the heightfield (rock tops are not flat per cell)
    rmse = float(np.sqrt(np.mean((g["height_mean"][terrain] - height[terrain]) ** 2)))
    assert rmse <= 0.5 * attrs["cell"], rmse
    # the route: the body origin, on the yard's ground, inside the yard
    route = g["route"]
    assert len(route) == 10 and np.all((route[:, 0] > 0) & (route[:, 0] < 8) & (route[:, 1] > 0) & (route[:, 1] < 6))


def test_observations_match_an_independent_count(yard, tmp_path):
    out = tmp_path / "m"
    run_map(yard, out, params=MapParams(source="ground_truth", reject_mixed=False, pictures=False), trials=[TRIAL])
    attrs, g = read_map(out / TRIAL / "map.h5")
    x0, y0 = attrs["origin"]
    c = attrs["cell"]
    rows, cols = attrs["shape"]
    frames = np.zeros((rows, cols), np.int64)
    points = np.zeros((rows, cols), np.int64)
    with Recording(Collection.open(yard).trial(TRIAL).recording_path) as rec:
        poses = rec.camera_poses()
        for k in range(rec.num_frames):
            d = rec.depth(k)
            p = rec.camera.backproject_depth(d)[(d > 0) & (d <= 6.0)]
            w = p @ poses[k, :3, :3].T + poses[k, :3, 3]
            cc = np.floor((w[:, 0] - x0) / c).astype(int)
            rr = np.floor((w[:, 1] - y0) / c).astype(int)
            np.add.at(points, (rr, cc), 1)
            u = np.unique(rr * cols + cc)
            frames.ravel()[u] += 1
    assert points.sum() == g["points"].sum()
    assert np.mean(points == g["points"]) > 0.999 and np.mean(frames == g["frames"]) > 0.999
    assert g["frames"].max() <= 10 and (g["frames"] >= 3).sum() > 0


def fake_properties(path: Path, classes) -> dict[str, np.ndarray]:
    rows = tuple(ClassProperties(c.id, c.name, True, "fit", 10, 0.2 + 0.3 * i, 0.05 + 0.02 * i, 20.0 + 5 * i,
                                 1.0 + i) for i, c in enumerate(classes.classes))
    save_properties(path, PropertyTable(rows))
    return {"mu": np.array([r.N_mu for r in rows]), "sigma": np.array([r.N_sigma for r in rows]),
            "phi_mu": np.array([r.phi_mu for r in rows]), "phi_sigma": np.array([r.phi_sigma for r in rows])}


def test_labels_vote_with_their_confidence_and_properties_follow_eq_7_to_9(yard, tmp_path, classes):
    """Propagated labels stand in: the ground truth, each frame's confidence 1 on even frames and 0.25 on odd
    ones; a cell's class probabilities are its confidence-weighted votes, its N and phi the mixture of them."""
    coll = tmp_path / "coll"
    shutil.copytree(yard, coll)
    t = Collection.open(coll).trial(TRIAL)
    for k in t.frames_in("ground_truth"):
        shutil.copy(t.frame_path("ground_truth", k), (t.dir / "labels").mkdir(exist_ok=True) or
                    t.frame_path("labels", k))
        (t.dir / "confidence").mkdir(exist_ok=True)
        write_label(t.frame_path("confidence", k), np.full((64, 96), 255 if k % 2 == 0 else 64, np.uint8))
    props = tmp_path / "properties.json"
    truth = fake_properties(props, classes)
    out = tmp_path / "m"
    run_map(coll, out, params=MapParams(properties=props, reject_mixed=False, pictures=False), trials=[TRIAL])
    attrs, g = read_map(out / TRIAL / "map.h5")
    # the votes of one cell seen by several frames with two classes, recounted from the frames
    mixed = (g["entropy"] > 0.3) & (g["frames"] >= 4)
    r, c = np.argwhere(mixed)[0]
    x0, y0 = attrs["origin"]
    cell = attrs["cell"]
    votes = np.zeros(len(classes.ids))
    with Recording(t.recording_path) as rec:
        poses = rec.camera_poses()
        for k in range(rec.num_frames):
            d = rec.depth(k)
            ok = (d > 0) & (d <= 6.0)
            p = rec.camera.backproject_depth(d)[ok] @ poses[k, :3, :3].T + poses[k, :3, 3]
            inside = (np.floor((p[:, 0] - x0) / cell) == c) & (np.floor((p[:, 1] - y0) / cell) == r)
            lab = np.asarray(__import__("PIL.Image", fromlist=["Image"]).open(t.frame_path("labels", k)))[ok][inside]
            for v in lab:
                votes[v] += 1.0 if k % 2 == 0 else 64 / 255
    p = votes / votes.sum()
    np.testing.assert_allclose(g["class_probability"][r, c], p, rtol=1e-5, atol=1e-6)
    mean = p @ truth["mu"]
    std = np.sqrt(p @ (truth["mu"] ** 2 + truth["sigma"] ** 2) - mean**2)  # eq. 9, law of total variance
    assert g["N_mean"][r, c] == pytest.approx(mean, rel=1e-5)
    assert g["N_std"][r, c] == pytest.approx(std, rel=1e-4)
    phi = p @ truth["phi_mu"]
    assert g["phi_mean"][r, c] == pytest.approx(phi, rel=1e-5)
    # a one-class cell carries that class's own mu and sigma
    sure = np.argwhere((g["entropy"] == 0) & (g["class"] == 0))[0]
    assert g["N_mean"][tuple(sure)] == pytest.approx(truth["mu"][0], rel=1e-6)
    assert g["N_std"][tuple(sure)] == pytest.approx(truth["sigma"][0], rel=1e-5)
    rep = read_json(out / TRIAL / "map.json", "map_report")
    assert rep["properties"]["file"] == str(props) and rep["properties"]["N_mean"]["max"] <= truth["mu"].max()


def test_the_ply_is_the_labelled_terrain_as_open3d_reads_it(gt_map, classes):
    attrs, g = read_map(gt_map / TRIAL / "map.h5")
    pcd = o3d.io.read_point_cloud(str(gt_map / TRIAL / "terrain.ply"))
    labelled = g["vote_weight"] > 0
    assert len(pcd.points) == labelled.sum()
    colors = np.round(np.asarray(pcd.colors) * 255).astype(np.uint8)
    np.testing.assert_array_equal(colors, classes.colors()[g["class"][labelled]])
    pts = np.asarray(pcd.points)
    np.testing.assert_allclose(pts[:, 2], g["height_mean"][labelled], atol=1e-6)
    assert pts[:, 0].min() >= attrs["origin"][0] and pts[:, 0].max() <= attrs["origin"][0] + attrs["shape"][1] * 0.02


@pytest.fixture(scope="module")
def full_map(yard, tmp_path_factory, classes) -> Path:
    """Trial 0 mapped with pictures and (made-up) properties: OUT/properties.json, OUT/maps/."""
    out = tmp_path_factory.mktemp("full_map")
    fake_properties(out / "properties.json", classes)
    assert main(["-q", "map", str(yard), str(out / "maps"), "--source", "ground_truth", "--trial", TRIAL,
                 "--properties", str(out / "properties.json")]) == 0
    return out


def test_files_schemas_and_the_printed_table(yard, full_map, tmp_path, capsys):
    out = full_map / "maps"
    rep = read_json(out / TRIAL / "map.json", "map_report")
    assert sorted(p.name for p in (out / TRIAL).iterdir()) == rep["files"]
    assert {"classes.png", "height.png", "N.png", "phi.png", "uncertainty.png", "observations.png"} <= set(rep["files"])
    for name in rep["files"]:
        if name.endswith(".png"):
            assert (out / TRIAL / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rep["frames"]["used"] == 10 and rep["ground"]["method"] == "world"
    # the pictures too: same bytes twice
    again = tmp_path / "again"
    assert main(["-q", "map", str(yard), str(again), "--source", "ground_truth", "--trial", TRIAL, "--properties",
                 str(full_map / "properties.json")]) == 0
    assert tree(again) == tree(out)
    # the printed table has the figures of map.json
    assert main(["map", str(yard), str(tmp_path / "shown"), "--source", "ground_truth", "--trial", TRIAL,
                 "--no-pictures"]) == 0
    err = capsys.readouterr().err
    assert TRIAL in err and str(rep["cells"]["observed"]) in err and str(rep["cells"]["labelled"]) in err
    tampered = tmp_path / "map.h5"
    shutil.copy(out / TRIAL / "map.h5", tampered)
    with h5py.File(tampered, "r+") as f:  # a tampered attribute: the schema catches it on reading
        f.attrs["cell"] = -1.0
    with pytest.raises(CtemError, match="field cell"):
        read_map(tampered)


def test_same_bytes_twice_and_with_two_workers(yard, gt_map, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["-q", "map", str(yard), str(a), "--source", "ground_truth", "--no-pictures"]) == 0
    assert main(["-q", "map", str(yard), str(b), "--source", "ground_truth", "--no-pictures", "--workers", "2"]) == 0
    assert tree(a) == tree(gt_map) == tree(b)


def test_a_dask_cluster_gives_the_bytes_of_a_local_run(yard, gt_map, client, tmp_path):
    out = tmp_path / "c"
    assert main(["-q", "map", str(yard), str(out), "--source", "ground_truth", "--no-pictures", "--cluster",
                 client.scheduler.address]) == 0
    assert tree(out) == tree(gt_map)


def test_a_dataset_freed_late_leaves_the_bytes_alone(yard, gt_map, tmp_path, monkeypatch):
    """Dask's profiler holds a worker's frames for milliseconds, so h5py may close a dataset after the next one is
    written (this made the test above flaky under load): every dataset kept open until the file closes must give
    the bytes of the run that closed each at once."""
    held: list = []
    create = h5py.Group.create_dataset

    def create_and_hold(self, *args, **kwargs):
        ds = create(self, *args, **kwargs)
        held.append(ds)
        return ds

    monkeypatch.setattr(h5py.Group, "create_dataset", create_and_hold)
    out = tmp_path / "held"
    assert main(["-q", "map", str(yard), str(out), "--source", "ground_truth", "--no-pictures"]) == 0
    assert len(held) >= 20  # ten grids per trial stayed open past the next write
    assert tree(out) == tree(gt_map)


def fake_predictions(coll: Path, path: Path, shape=(64, 96), names=None) -> None:
    """A predict-properties maps.h5 whose arg-max class is the ground truth (optionally of another size)."""
    c = Collection.open(coll)
    from PIL import Image

    with h5py.File(path, "w") as f:
        f.attrs["classes"] = names or c.classes.names
        for t in c.trials():
            for k in t.frames_in("ground_truth"):
                lab = np.asarray(Image.open(t.frame_path("ground_truth", k)))
                f.create_dataset(f"{t.id}/{k:06d}/class", data=np.ascontiguousarray(lab[: shape[0], : shape[1]]))


def test_predictions_map_like_their_classes(yard, gt_map, tmp_path):
    preds = tmp_path / "pred"
    preds.mkdir()
    fake_predictions(yard, preds / "maps.h5")
    out = tmp_path / "m"
    assert main(["-q", "map", str(yard), str(out), "--source", "predictions", "--predictions", str(preds),
                 "--trial", TRIAL, "--no-pictures"]) == 0
    _, g = read_map(out / TRIAL / "map.h5")
    _, want = read_map(gt_map / TRIAL / "map.h5")
    np.testing.assert_array_equal(g["class"], want["class"])
    np.testing.assert_array_equal(g["frames"], want["frames"])


def test_other_ground_planes_agree_on_the_yard(yard, tmp_path):
    for ground in ("poses", "fit"):
        params = MapParams(source="ground_truth", ground=ground, pictures=False)
        run_map(yard, tmp_path / ground, params=params, trials=[TRIAL])
        attrs, _ = read_map(tmp_path / ground / TRIAL / "map.h5")
        tilt = np.degrees(np.arccos(attrs["ground_up"][2]))
        assert attrs["ground"] == ground and tilt < 5.0, (ground, tilt)


def bad_cases(yard: Path, tmp: Path) -> list[tuple[list[str], str]]:
    img = tmp / "coll_img"
    shutil.copytree(yard, img)
    (img / "trials" / "imgonly" / "images").mkdir(parents=True)
    write_label(img / "trials" / "imgonly" / "images" / "000000.png", np.zeros((4, 4), np.uint8))
    small = tmp / "small"
    small.mkdir()
    fake_predictions(yard, small / "maps.h5", shape=(60, 96))
    other = tmp / "other"
    other.mkdir()
    fake_predictions(yard, other / "maps.h5", names=["a", "b", "c", "d", "e", "f"])
    gt = ["--source", "ground_truth"]
    return [
        ([str(img), "--trial", "imgonly", *gt], "image-only"),
        ([str(yard), *gt, "--cell", "0"], "--cell must be > 0"),
        ([str(yard), *gt, "--cell", "nan"], "--cell must be a finite number"),
        ([str(yard), *gt, "--cell", "0.0005"], "at most 100,000,000"),
        ([str(yard), "--source", "predictions", "--predictions", str(small)], "predictions of another size"),
        ([str(yard), "--source", "predictions", "--predictions", str(other)], "another class map"),
    ]


def test_bad_input_is_one_line_and_writes_nothing(yard, tmp_path, capsys):
    for args, needle in bad_cases(yard, tmp_path):
        out = tmp_path / "out"
        code = main([args[0], str(out), *args[1:]][:0] + ["map", args[0], str(out), *args[1:]])
        err = capsys.readouterr().err.strip()
        assert code == 1, (args, err)
        assert needle in err and err.startswith("error:") and len(err.splitlines()) == 1, (args, err)
        assert not out.exists(), args


def test_the_report_section_shows_the_pictures_and_escapes_the_data(full_map, tmp_path):
    from ctem.report.terrain_map import find_maps, terrain_map_section

    out = tmp_path / "m"
    shutil.copytree(full_map / "maps", out)
    rep = json.loads((out / TRIAL / "map.json").read_text())
    rep["ground"]["note"] = "<script>alert(1)</script>"
    (out / TRIAL / "map.json").write_text(json.dumps(rep))
    assert find_maps(out) == {TRIAL: out / TRIAL}
    page = terrain_map_section(out / TRIAL, tmp_path / "report" / "maps", "maps")
    assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    pictures = [n for n in rep["files"] if n.endswith(".png")]
    assert len(pictures) == 6
    for name in pictures:
        assert f'src="maps/{name}"' in page and (tmp_path / "report" / "maps" / name).is_file()
    assert all(f"> {c}</li>" in page for c in ("soil", "rock", "background"))  # the legend
    assert f"{rep['cells']['observed']} observed" in page and f"{rep['route']['length_m']:.2f} m driven" in page
    assert "N mean" in page and "phi mean" in page


def test_ctem_report_shows_the_maps_beside_the_collection(yard, full_map, tmp_path):
    """``ctem report COLLECTION MAPS OUT``: a page of the maps, linked from the overview, its pictures copied, a
    picture that links out of the map folder not copied (a problem line instead)."""
    maps = tmp_path / "maps"
    shutil.copytree(full_map / "maps", maps)
    outside = tmp_path / "secret.png"
    shutil.copy(maps / TRIAL / "classes.png", outside)
    (maps / TRIAL / "height.png").unlink()
    (maps / TRIAL / "height.png").symlink_to(outside)
    assert main(["-q", "report", str(yard), str(maps), str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "maps-maps" / "index.html").read_text()
    assert f"Terrain map: {TRIAL}" in page and "Content-Security-Policy" in page
    assert (tmp_path / "rep" / "maps-maps" / TRIAL / "classes.png").is_file()
    assert not (tmp_path / "rep" / "maps-maps" / TRIAL / "height.png").exists()
    assert "height.png" in page and "outside" in page  # the refusal is named on the page
    assert 'href="maps-maps/index.html"' in (tmp_path / "rep" / "index.html").read_text()
