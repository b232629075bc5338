"""Real recordings by others (../shared/data): 7-Scenes redkitchen through import-rgbd and label propagation,
MarsScapes panoramas through import-images with a class map onto the CTEM classes."""

from __future__ import annotations

import fnmatch
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ctem.geometry.se3 import invert
from ctem.io.classes import default_ctem
from ctem.io.importers import import_rgbd
from ctem.io.importers.batch import IMAGES_COLUMNS, read_manifest_csv
from ctem.io.importers.images import import_images
from ctem.io.importers.params import ImportRgbdParams
from ctem.io.labels import read_label, read_rgb
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.labels.colour_clusters import colour_codebook, quantise_colours
from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SCENES = DATA / "7scenes-redkitchen"
MARS = DATA / "marsscapes-sample"
C = default_ctem()


@pytest.fixture(scope="module")
def kitchen(tmp_path_factory) -> Recording:
    if not SCENES.is_dir():
        pytest.skip(f"real data not available: {SCENES} is absent (a clone without ../shared)")
    root = tmp_path_factory.mktemp("real") / "coll"
    out = import_rgbd(SCENES, root, "redkitchen", params=ImportRgbdParams(format="7scenes")).path
    rec = Recording(out / "recording.h5")
    yield rec
    rec.close()


def _warp_difference(rec: Recording, a: int, b: int, T_b_a: np.ndarray) -> tuple[float, float, float]:
    """Mean |colour| difference of frame a's pixels and frame b: not warped, warped by T_b_a; and the share
    of warped pixels whose depth agrees with b's within 5 cm."""
    cam = rec.camera
    z = rec.depth(a)
    ca, cb = rec.color(a).astype(float), rec.color(b).astype(float)
    v, u = np.nonzero(z > 0)
    p = cam.backproject(np.stack([u, v], -1).astype(float), z[v, u])
    uv, zz = cam.project(p @ T_b_a[:3, :3].T + T_b_a[:3, 3])
    ub, vb = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    ok = (zz > 0) & (ub >= 0) & (ub < cam.width) & (vb >= 0) & (vb < cam.height)
    warped = float(np.abs(ca[v[ok], u[ok]] - cb[vb[ok], ub[ok]]).mean())
    agree = float(np.mean(np.abs(rec.depth(b)[vb[ok], ub[ok]] - zz[ok]) < 0.05))
    return float(np.abs(ca[v, u] - cb[v, u]).mean()), warped, agree


def test_sevenscenes_import_reads_frames_intrinsics_and_pose_direction(kitchen):
    rec = kitchen
    assert rec.num_frames == 30 and rec.shape == (480, 640)
    np.testing.assert_allclose(rec.info.K, [[585, 0, 320], [0, 585, 240], [0, 0, 1]])
    np.testing.assert_allclose(np.diff(rec.stamps), 1 / 30)
    assert np.array_equal(rec.color(7), np.asarray(Image.open(SCENES / "frame-000157.color.png").convert("RGB")))
    poses = rec.camera_poses()
    raw = np.loadtxt(SCENES / "frame-000163.pose.txt")
    np.testing.assert_allclose(poses[13], raw, atol=2e-4)  # the file's rotation is orthonormal to 1e-4 only
    # the data README's check: 150 -> 155 colour difference drops from about 26 to about 8 when warped
    nowarp, warped, agree = _warp_difference(rec, 0, 5, invert(poses[5]) @ poses[0])
    assert 23 < nowarp < 29 and warped < 10 and agree > 0.85
    _, wrong, _ = _warp_difference(rec, 0, 5, poses[5] @ invert(poses[0]))  # poses read the other way round
    assert wrong > nowarp


def test_sevenscenes_propagated_pseudo_labels_beat_no_warp(kitchen):
    rec = kitchen
    poses = rec.camera_poses()
    centres = colour_codebook(rec.color(0))
    key_label = quantise_colours(rec.color(0), centres)  # classes 0..5: the CTEM ids
    C.check_labels(key_label, "pseudo-label")
    key = KeyFrame.build(0, key_label, rec.depth(0), poses[0])
    params = PropagationParams(window=30, max_keys=1)
    for t in (5, 10, 20, 29):
        res = propagate_frame(rec.depth(t), poses[t], t, [key], rec.camera, params)
        own = quantise_colours(rec.color(t), centres)  # the target's own quantisation with the key's codebook
        m = res.label != 255
        assert m.mean() > 0.4, t
        propagated = float(np.mean(res.label[m] == own[m]))
        no_warp = float(np.mean(key_label[m] == own[m]))
        assert propagated > no_warp + 0.15, (t, propagated, no_warp)


#: the project's MarsScapes files (the class map, the collection's classes, the trials by groups of sols)
PROJECT_MARS = Path(__file__).resolve().parents[1] / "data" / "marsscapes"
#: the class list of ../shared/data/README.md, independently: raw id -> the paper's class (None: ignored)
README_IDS = {0: "soil", 1: "bedrock", 2: "gravel", 3: "soil", 4: "rock", 5: None, 6: "background", 7: None}


def test_marsscapes_panoramas_import_with_the_class_map(tmp_path):
    if not MARS.is_dir():
        pytest.skip(f"real data not available: {MARS} is absent (a clone without ../shared)")
    cmap = PROJECT_MARS / "class_map.json"
    out = import_images(MARS, tmp_path / "coll", "marsscapes", class_map=cmap).path
    trial = Collection.open(tmp_path / "coll").trial("marsscapes")
    assert trial.image_only
    names = sorted(p.name for p in (MARS / "images").iterdir())
    assert trial.frames_in("annotations") == list(range(len(names))) and len(names) == 43  # ../shared/data/README.md
    # an independent mapping of the raw ids, by the README's class list
    lut = np.full(256, 255, np.uint8)
    for raw_id, ctem_name in README_IDS.items():
        if ctem_name is not None:
            lut[raw_id] = C.id_of(ctem_name)
    for k, name in enumerate(names):
        raw = np.asarray(Image.open(MARS / "labels" / name))
        got = read_label(trial.frame_path("annotations", k), raw.shape, C)
        assert np.array_equal(got, lut[raw]), name
        assert read_rgb(trial.frame_path("images", k)).shape == raw.shape + (3,)
    manifest = read_json(out / "import.json", "import")
    assert [f["color"] for f in manifest["frames"]] == [f"images/{n}" for n in names]


def test_marsscapes_trials_are_groups_of_nearby_sols():
    """data/marsscapes/manifest.csv cuts the 43 panoramas into trials of consecutive sols: every panorama in
    exactly one trial, and the trials' sol ranges do not overlap (a split by trial never puts neighbours of one
    stretch of terrain on both sides)."""
    if not MARS.is_dir():
        pytest.skip(f"real data not available: {MARS} is absent (a clone without ../shared)")
    rows = read_manifest_csv(PROJECT_MARS / "manifest.csv", IMAGES_COLUMNS, ("source",))
    names = sorted(p.name for p in (MARS / "images").iterdir())
    groups = {r.trial: [n for n in names if fnmatch.fnmatchcase(n, r.images_glob)] for r in rows}
    assert all(r.source.resolve() == MARS.resolve() for r in rows)
    assert sorted(n for g in groups.values() for n in g) == names  # each once
    sols = [[int(n.split("_")[0]) for n in g] for g in groups.values()]
    spans = sorted((min(s), max(s)) for s in sols)
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:], strict=False)), spans
    assert len(groups) >= 5 and min(len(g) for g in groups.values()) >= 3
