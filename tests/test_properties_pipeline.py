"""fit-properties, predict-properties and evaluate-routes on a small synthetic collection made here."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest
import torch
from properties_fakes import CheckerYard, WavyPath, make_checkpoint, make_collection

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.classes import ClassInfo, ClassMap, default_ctem
from ctem.io.schema import read_json
from ctem.properties import mixture
from ctem.properties.evaluate import evaluate_routes
from ctem.properties.fit_collection import fit_properties
from ctem.properties.params import PredictParams, RouteParams
from ctem.properties.predict import predict_properties
from ctem.properties.routes import FULL_SCALE
from ctem.properties.table import load_properties

TABLE_VI = {"soil": (1.36, 0.25, 29.6, 8.9), "stony soil": (1.28, 0.32, 36.9, 8.6), "gravel": (0.92, 0.27, 36.5, 12.4)}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("props")
    coll = root / "coll"
    path = WavyPath(duration=120.0, speed=0.18, weave=0.8, period=40.0)
    make_collection(coll, duration=120.0, yard=CheckerYard(cell=0.5), path=path, seed=3)
    out = root / "fit"
    table = fit_properties(coll, out).table
    ckpt = make_checkpoint(root / "ckpt.pt", default_ctem())
    return {"root": root, "coll": coll, "out": out, "table": table, "ckpt": ckpt}


def _truth_patches(out, name):
    """Distinct true (N, phi) draws (one per patch) among the samples used for class ``name``."""
    classes = default_ctem()
    rows = list(csv.DictReader(open(out / "estimates.csv")))
    cid = str(classes.id_of(name))
    return {(r["truth_N"], r["truth_phi_deg"]) for r in rows if r["class"] == cid}


def test_fitted_class_means_are_close_to_truth_and_table_vi(world):
    obj = read_json(world["out"] / "properties.json", "properties")
    rows = {c["name"]: c for c in obj["classes"]}
    for name, (n_mu, n_sd, p_mu, p_sd) in TABLE_VI.items():
        c, truth = rows[name], obj["truth_check"][name]
        assert c["source"] == "fit" and c["samples"] >= 100
        # the estimator and the class assignment: fit vs the true values of the very samples used
        assert abs(c["N"]["mu"] - truth["N"]["mu"]) < 0.03
        assert abs(c["phi"]["mu"] - truth["phi"]["mu"]) < 1.0
        # the generating distribution: per-patch draws, so the tolerance is 3 standard errors over the
        # number of patches driven (plus the estimator's own 0.03 / 1 deg)
        k = len(_truth_patches(world["out"], name))
        assert k >= 8
        assert abs(c["N"]["mu"] - n_mu) < 3 * n_sd / np.sqrt(k) + 0.03, (name, k)
        assert abs(c["phi"]["mu"] - p_mu) < 3 * p_sd / np.sqrt(k) + 1.0, (name, k)
    assert obj["label_check"]["agreement"] > 0.95


def test_undrivable_and_unobservable_classes_come_from_the_class_map(world):
    rows = world["table"].by_name()
    assert rows["rock"].source == "class map" and "not drivable" in rows["rock"].note
    assert rows["background"].source == "class map"
    # bedrock sinks micrometres: its samples are skipped as unobservable, the class map's values are used
    assert rows["bedrock"].source == "class map" and "fewer than min_samples" in rows["bedrock"].note
    assert (rows["bedrock"].N_mu, rows["bedrock"].phi_sigma) == (0.10, 18.7)
    skipped = world["table"].meta["data"]["skipped"]
    assert skipped["sinkage outside (min_sinkage, r]"] > 500
    data = world["table"].meta["data"]
    assert data["used_samples"] == sum(c.samples for c in world["table"].classes)
    n_csv = sum(1 for _ in open(world["out"] / "estimates.csv")) - 1
    assert n_csv == data["used_samples"]
    assert (world["out"] / "histograms.png").stat().st_size > 10_000


def test_predicted_maps_are_the_mixture_of_the_network_probabilities(world):
    out = world["root"] / "pred"
    props = world["out"] / "properties.json"
    predict_properties(world["coll"], world["ckpt"], props, out, params=PredictParams(every=40, pictures=1))
    from ctem.io.recording import Recording
    from ctem.seg.augment import normalize
    from ctem.seg.train import load_checkpoint

    model, _ = load_checkpoint(world["ckpt"])
    table = load_properties(props, default_ctem())
    arr = table.arrays(default_ctem())
    with Recording(world["coll"] / "trials" / "trial_000" / "recording.h5") as rec:
        image = rec.color(40)
    with torch.no_grad():
        prob = torch.softmax(model(torch.from_numpy(normalize(image))[None]), 1)[0].permute(1, 2, 0).numpy()
    mean, std = mixture(prob.astype(np.float64), arr["phi_mu"], arr["phi_sigma"])
    with h5py.File(out / "maps.h5") as f:
        g = f["trial_000/000040"]
        np.testing.assert_allclose(g["phi_mean"][()], mean, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(g["phi_std"][()], std, rtol=1e-5, atol=1e-4)
        assert g["N_mean"].dtype == np.float32 and g["N_mean"].shape == (48, 64)
        assert all(np.isfinite(g[k][()]).all() for k in ("N_mean", "N_std", "phi_mean", "phi_std"))
    assert len(list((out / "pictures").glob("*.png"))) == 1


def test_routes_metrics_match_their_definitions_on_the_pairs(world):
    out = world["root"] / "routes"
    res = evaluate_routes(world["coll"], world["ckpt"], world["out"] / "properties.json",
                          params=RouteParams(lookahead=12.0, every=10), out=out).to_json()
    assert read_json(out / "routes.json", "routes")["counts"]["pairs"] == res["counts"]["pairs"] > 100
    rows = list(csv.DictReader(open(out / "route_samples.csv")))
    for prop in ("N", "phi"):
        mu = np.array([float(r[f"{prop}_mean"]) for r in rows])
        sd = np.array([float(r[f"{prop}_std"]) for r in rows])
        x = np.array([float(r[f"in_situ_{prop}"]) for r in rows])
        lo, hi = FULL_SCALE[prop]
        # the CSV holds 6 significant digits
        assert res["network"][prop]["full_scale_error"] == pytest.approx(np.mean(np.abs(mu - x)) / (hi - lo), rel=1e-4)
        assert res["network"][prop]["coverage"] == pytest.approx(np.mean(np.abs(x - mu) <= sd), abs=2e-3)
    # the oracle (true labels) is much better than an untrained network on N, and the in-situ estimates
    # are close to the truth
    assert res["oracle"]["N"]["full_scale_error"] < 0.12 < res["network"]["N"]["full_scale_error"]
    assert res["in_situ_vs_truth"]["N"]["mean_abs_error"] < 0.05
    assert (out / "route_trial_000.png").is_file()
    text = json.dumps(res)
    assert "0.585" in text and "0.125" in text  # the paper's figures beside ours


def test_cli_reports_a_too_short_lookahead(world, capsys):
    rc = main(["evaluate-routes", str(world["coll"]), "--model", str(world["ckpt"]), "--properties",
               str(world["out"] / "properties.json"), "--every", "20"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "error: --lookahead 3 s: no route sample was seen ahead" in err and "use a longer lookahead" in err


def test_properties_missing_a_class_and_a_checkpoint_for_another_class_map(world, tmp_path):
    obj = json.loads((world["out"] / "properties.json").read_text())
    obj["classes"] = [c for c in obj["classes"] if c["name"] != "gravel"]
    bad = tmp_path / "properties.json"
    bad.write_text(json.dumps(obj))
    with pytest.raises(CtemError, match="class 'gravel' \\(id 2\\) of the class map is missing"):
        predict_properties(world["coll"], world["ckpt"], bad, tmp_path / "p1")
    other = ClassMap(tuple(ClassInfo(i, f"c{i}", (i, i, i)) for i in range(6)))
    ck = make_checkpoint(tmp_path / "other.pt", other)
    with pytest.raises(CtemError, match="another class map"):
        predict_properties(world["coll"], ck, world["out"] / "properties.json", tmp_path / "p2")
    assert not (tmp_path / "p1").exists() and not (tmp_path / "p2").exists()


def test_fit_cli_refuses_to_overwrite_and_is_deterministic(world, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["-q", "fit-properties", str(world["coll"]), str(a)]) == 0
    assert main(["-q", "fit-properties", str(world["coll"]), str(b)]) == 0
    for f in ("properties.json", "estimates.csv", "histograms.png"):
        assert (a / f).read_bytes() == (b / f).read_bytes()
    assert main(["-q", "fit-properties", str(world["coll"]), str(a)]) == 1


def test_trials_without_wheel_logs_or_labels_are_skipped_with_a_count(world, tmp_path):
    import shutil

    coll = tmp_path / "c"
    shutil.copytree(world["coll"], coll)
    make_collection(coll, duration=4.0, wheels=False, trial_id="trial_001")
    t2 = coll / "trials" / "trial_002"
    shutil.copytree(coll / "trials" / "trial_000", t2)
    shutil.rmtree(t2 / "annotations")
    shutil.rmtree(t2 / "ground_truth")
    table = fit_properties(coll, tmp_path / "fit").table
    data = table.meta["data"]
    assert data["trials"] == ["trial_000"]
    assert data["trials_without_wheel_logs"] == ["trial_001"]
    assert data["trials_without_labels"] == ["trial_002"]
    with pytest.raises(CtemError, match="no trial has both wheel logs"):
        fit_properties(coll, tmp_path / "fit2", trials=["trial_001", "trial_002"])


def test_predict_on_a_dataset_folder(world, tmp_path):
    from ctem.io.labels import write_rgb

    ds = tmp_path / "ds"
    default_ctem().save(ds / "classes.json")
    rng = np.random.default_rng(0)
    for stem in ("a", "b"):
        write_rgb(ds / "img_dir" / "test" / f"{stem}.png", rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    out = tmp_path / "maps"
    assert main(["-q", "predict-properties", str(ds), str(out), "--model", str(world["ckpt"]), "--properties",
                 str(world["out"] / "properties.json"), "--pictures", "0"]) == 0
    with h5py.File(out / "maps.h5") as f:
        assert sorted(f["test"]) == ["a", "b"]
        assert f["test/a/N_std"].shape == (48, 64)
    assert main(["-q", "predict-properties", str(tmp_path / "nothing"), str(tmp_path / "m2"), "--model",
                 str(world["ckpt"]), "--properties", str(world["out"] / "properties.json")]) == 1
