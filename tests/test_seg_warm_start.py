"""``train --init``: a training that starts from another run's weights, its classes matched by name (the yard's
six onto a real dataset's), checked against the tensors themselves; a checkpoint of another network, or without
its class names, is one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from seg_fixtures import make_tiny_dataset

from ctem.cli import main
from ctem.errors import CtemError
from ctem.seg.config import TrainConfig
from ctem.seg.models import build
from ctem.seg.train import CHECKPOINT_FORMAT, train
from ctem.seg.warm_start import class_axes, file_digest, warm_start

NAMES = ["soil", "stony soil", "gravel", "bedrock", "rock", "background"]  # the tiny dataset's (default_ctem)


def _save(path: Path, model: torch.nn.Module, names: list[str], name: str = "dabnet-lite", **extra) -> Path:
    ckpt = {"format": CHECKPOINT_FORMAT, "version": 1, "num_classes": len(names), "class_names": names,
            "config": {"model": name, "options": {}}, "model_state": model.state_dict(), **extra}
    torch.save(ckpt, path)
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("warm") / "ds", n_train=4, n_val=0, n_test=1, size=(32, 48))


def test_classes_matched_by_name_fresh_ones_kept_others_dropped(tmp_path):
    theirs = ["background", "rock", "soil", "sky"]  # reordered, three of ours, one we lack
    torch.manual_seed(1)
    src = build("dabnet-lite", len(theirs))
    ckpt = _save(tmp_path / "c.pt", src, theirs)
    torch.manual_seed(2)
    model = build("dabnet-lite", len(NAMES))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    report = warm_start(model, ckpt, NAMES, "dabnet-lite", {}, lambda n: build("dabnet-lite", n))
    assert report["classes_matched"] == ["soil", "rock", "background"]
    assert report["classes_fresh"] == ["stony soil", "gravel", "bedrock"]
    assert report["sha256"] == file_digest(ckpt)
    axes = class_axes(lambda n: build("dabnet-lite", n), len(NAMES))
    assert set(axes) == {"classifier.conv.weight"}
    got, s = model.state_dict(), src.state_dict()
    for k, v in got.items():
        if k in axes:
            for i, n in enumerate(NAMES):
                want = s[k][theirs.index(n)] if n in theirs else before[k][i]
                torch.testing.assert_close(v[i], want, rtol=0, atol=0)
        else:
            torch.testing.assert_close(v, s[k], rtol=0, atol=0)


def test_a_class_axis_that_is_not_the_first(tmp_path):
    """ESNet's last layer is a transposed convolution: its classes are the weight's second axis."""
    theirs = ["rock", "soil"]
    torch.manual_seed(3)
    src = build("esnet", 2)
    model = build("esnet", 3)
    ckpt = _save(tmp_path / "e.pt", src, theirs, name="esnet")
    warm_start(model, ckpt, ["soil", "gravel", "rock"], "esnet", {}, lambda n: build("esnet", n))
    w, ws = model.state_dict()["classifier.weight"], src.state_dict()["classifier.weight"]
    torch.testing.assert_close(w[:, 0], ws[:, 1], rtol=0, atol=0)
    torch.testing.assert_close(w[:, 2], ws[:, 0], rtol=0, atol=0)


def test_training_starts_from_the_checkpoint(dataset, tmp_path):
    first = train(dataset, tmp_path / "a", config=TrainConfig(epochs=1, seed=0, validate=False))
    ckpt = tmp_path / "a" / "checkpoint.pt"
    cfg = TrainConfig(epochs=1, seed=5, lr=1e-12, validate=False, init=str(ckpt))  # a step that moves nothing
    second = train(dataset, tmp_path / "b", config=cfg)
    start = first.model.state_dict()
    for k, v in second.model.state_dict().items():
        if v.is_floating_point() and "running" not in k:  # parameters: Adam's step is ~lr; BN statistics move
            torch.testing.assert_close(v, start[k], rtol=0, atol=1e-9)
    meta = json.loads((tmp_path / "b" / "train.json").read_text())
    assert meta["init"]["sha256"] == file_digest(ckpt) and meta["init"]["classes_fresh"] == []
    assert meta["config"]["init"] == str(ckpt)
    third = train(dataset, tmp_path / "c", config=TrainConfig(epochs=1, seed=5, lr=1e-12, validate=False))
    moved = max(float((v - start[k]).abs().max()) for k, v in third.model.state_dict().items()
                if v.is_floating_point() and "running" not in k)
    assert moved > 1e-3  # without --init the same run starts elsewhere


def test_bad_checkpoints_are_one_line(dataset, tmp_path, capsys):
    other = _save(tmp_path / "other.pt", build("esnet", len(NAMES)), NAMES, name="esnet")
    torch.save({"format": CHECKPOINT_FORMAT, "version": 1, "num_classes": 6, "config": {"model": "dabnet-lite"},
                "model_state": build("dabnet-lite", 6).state_dict()}, tmp_path / "nonames.pt")
    (tmp_path / "text.pt").write_text("not a checkpoint")
    cases = [(other, "same network"), (tmp_path / "nonames.pt", "class_names"), (tmp_path / "text.pt", "not a ctem"),
             (tmp_path / "missing.pt", "not found")]
    for path, message in cases:
        code = main(["train", str(dataset), str(tmp_path / "out"), "--epochs", "1", "--init", str(path)])
        err = capsys.readouterr().err
        assert code == 1 and message in err and err.strip().count("\n") == 0 and "Traceback" not in err, err
        assert not (tmp_path / "out" / "checkpoint.pt").exists()
    with pytest.raises(CtemError, match="class_names"):
        warm_start(build("dabnet-lite", 6), tmp_path / "nonames.pt", NAMES, "dabnet-lite", {},
                   lambda n: build("dabnet-lite", n))


def test_studies_start_every_run_from_the_checkpoint(dataset, tmp_path, capsys):
    from ctem.seg.studies import StudiesParams, run_studies

    train(dataset, tmp_path / "a", config=TrainConfig(epochs=1, seed=0, validate=False, size=(32, 48)))
    ckpt = tmp_path / "a" / "checkpoint.pt"
    base = dict(budget_minutes=1.0, headline_share=0.0, seeds=(0,), max_epochs=1, size=(32, 48),
                models=("dabnet-lite",), studies=("table5",), ratios=(), peer=None, workers=0, threads=1,
                profile_size=(32, 48), profile_threads=1, fps_warmup=0, fps_repeats=1, overlays=0,
                fresh_process=False)
    report = run_studies(dataset, tmp_path / "r", params=StudiesParams(**base, init=str(ckpt)), work=tmp_path / "w")
    (rec,) = report.records
    assert rec["spec"]["init"] == file_digest(ckpt)
    meta = json.loads((tmp_path / "w" / "dabnet-lite" / "train.json").read_text())
    assert meta["init"]["sha256"] == file_digest(ckpt)
    assert main(["-q", "studies", "--report-only", "--results", str(tmp_path / "r"), "--doc",
                 str(tmp_path / "r.md")]) == 0
    assert "every run started from the weights of `" + str(ckpt) + "`" in (tmp_path / "r.md").read_text()
    # a run of another network cannot start from it: one line, nothing run
    code = main(["studies", str(dataset), "--results", str(tmp_path / "r2"), "--models", "dabnet-lite,contextnet",
                 "--studies", "table5", "--ratios", "none", "--seeds", "0", "--peer", "none", "--size", "32x48",
                 "--max-epochs", "1", "--init", str(ckpt)])
    err = capsys.readouterr().err
    assert code == 1 and "start only runs of its network" in err and "Traceback" not in err, err
    assert not (tmp_path / "r2" / "runs").exists()
