"""Training: the loss falls and mIoU rises on a tiny overfit set, resume, torchrun DDP on CPU, bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from seg_fixtures import make_tiny_dataset

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.schema import read_json
from ctem.seg.data import EvalSet, collate_eval, open_dataset
from ctem.seg.metrics import evaluate, scores
from ctem.seg.train import TrainConfig, load_checkpoint, train
from ctem.stage import ParamError

FAST = dict(batch_size=4, workers=0, threads=1, size=(32, 48))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("seg") / "ds", n_train=8, n_val=2, n_test=3)


def _miou(model, ds, split):
    items = [(s.image, s.annotation) for s in ds.split(split)]
    loader = torch.utils.data.DataLoader(EvalSet(items, (32, 48), ds.classes), batch_size=4, collate_fn=collate_eval)
    cm, _ = evaluate(model, loader, ds.classes.num_classes)
    return scores(cm)["miou"]


def test_short_training_lowers_the_loss_and_raises_miou(dataset, tmp_path):
    ds = open_dataset(dataset)
    torch.manual_seed(0)
    from ctem.seg.models import build

    before = _miou(build("dabnet-lite", 6), ds, "train")
    cfg = TrainConfig(epochs=8, lr=1e-2, augment=False, validate=False, **FAST)
    result = train(ds, tmp_path / "run", config=cfg)
    losses = [h["loss"] for h in result.history]
    assert losses[-1] < 0.5 * losses[0]
    after = _miou(result.model, ds, "train")
    assert after > before + 0.2 and after > 0.5
    meta = read_json(tmp_path / "run" / "train.json", "train")
    assert meta["epochs_done"] == 8 and len(meta["history"]) == 8
    assert meta["config"]["lr"] == 1e-2 and meta["config"]["weight_decay"] == 5e-4
    np.testing.assert_allclose([h["lr"] for h in meta["history"]][:3], [1e-2, 9.6e-3, 9.216e-3])
    # the checkpoint rebuilds the same network
    model, ckpt = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ckpt["epoch"] == 8 and ckpt["model"] == "dabnet-lite"
    assert _miou(model, ds, "train") == pytest.approx(after)


def test_resume_continues_from_the_checkpoint_epoch(dataset, tmp_path):
    cfg = TrainConfig(epochs=2, validate=False, **FAST)
    straight = train(dataset, tmp_path / "a", config=cfg)
    train(dataset, tmp_path / "b", config=TrainConfig(epochs=1, validate=False, **FAST))
    resumed = train(dataset, tmp_path / "b", config=TrainConfig(epochs=2, validate=False, **FAST), resume=True)
    assert [h["epoch"] for h in resumed.history] == [1, 2]
    assert resumed.history[1]["lr"] == pytest.approx(1e-3 * 0.96)
    assert resumed.history[1]["loss"] == pytest.approx(straight.history[1]["loss"], rel=1e-5)
    for (k, a), b in zip(straight.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.allclose(a.float(), b.float(), atol=1e-6), k
    # already done: resuming to the same epoch count trains nothing
    again = train(dataset, tmp_path / "b", config=TrainConfig(epochs=2, validate=False, **FAST), resume=True)
    assert len(again.history) == 2


def test_time_limit_stops_before_an_epoch_that_would_end_past_it(dataset, tmp_path):
    """A limit shorter than one epoch: one epoch (the guaranteed one), stopped by time, with the weights of a plain
    one-epoch run; resuming counts the epochs already trained and takes its limit from the new configuration."""
    limited = train(dataset, tmp_path / "t", config=TrainConfig(epochs=3, seed=2, time_limit_s=1e-6, **FAST))
    assert limited.stopped_by == "time" and [h["epoch"] for h in limited.history] == [1]
    assert limited.history[0]["wall_seconds"] > 0
    meta = read_json(tmp_path / "t" / "train.json", "train")
    assert meta["config"]["time_limit_s"] == 1e-6 and meta["config"]["epochs"] == 3 and meta["epochs_done"] == 1
    plain = train(dataset, tmp_path / "p", config=TrainConfig(epochs=1, seed=2, **FAST))
    assert plain.stopped_by == "epochs"
    assert limited.history[0]["loss"] == plain.history[0]["loss"]
    ref = plain.model.state_dict()
    for k, v in limited.model.state_dict().items():
        assert torch.equal(v, ref[k]), k
    # resumed under the same limit: the first epoch's time already fills it, nothing more is trained
    again = train(dataset, tmp_path / "t", config=TrainConfig(epochs=3, time_limit_s=1e-6, **FAST), resume=True)
    assert again.stopped_by == "time" and len(again.history) == 1
    # resumed with a generous limit: on to the epoch count
    longer = train(dataset, tmp_path / "t", config=TrainConfig(epochs=2, time_limit_s=1e6, **FAST), resume=True)
    assert longer.stopped_by == "epochs" and [h["epoch"] for h in longer.history] == [1, 2]
    assert read_json(tmp_path / "t" / "train.json", "train")["config"]["time_limit_s"] == 1e6
    with pytest.raises(ParamError, match="^time_limit_s must be > 0, got 0$"):
        TrainConfig(time_limit_s=0)


def test_existing_run_needs_overwrite_or_resume(dataset, tmp_path):
    train(dataset, tmp_path / "r", config=TrainConfig(epochs=1, validate=False, **FAST))
    with pytest.raises(CtemError, match="--overwrite"):
        train(dataset, tmp_path / "r", config=TrainConfig(epochs=1, validate=False, **FAST))
    with pytest.raises(CtemError, match="no checkpoint to resume"):
        train(dataset, tmp_path / "empty", config=TrainConfig(epochs=1, **FAST), resume=True)


def test_cli_train_with_validation_and_workers(dataset, tmp_path):
    rc = main(["--quiet", "train", str(dataset), str(tmp_path / "cli"), "--model", "dabnet", "--modules", "2,2",
               "--epochs", "1", "--batch-size", "4", "--size", "33x47", "--workers", "1", "--threads", "1"])
    assert rc == 0
    meta = read_json(tmp_path / "cli" / "train.json", "train")
    assert meta["options"] == {"modules": [2, 2]} and meta["size"] == [33, 47]
    assert meta["history"][0]["val_miou"] is not None and meta["history"][0]["images"] == 8
    assert 0.0 <= meta["history"][0]["loader_share"] <= 1.0


def test_bad_input_is_a_clear_error(dataset, tmp_path):
    assert main(["train", str(dataset), str(tmp_path / "x"), "--model", "nonet", "--epochs", "1"]) == 1
    if not torch.cuda.is_available():
        with pytest.raises(CtemError, match="CUDA is not available"):
            train(dataset, tmp_path / "y", config=TrainConfig(epochs=1, device="cuda", **FAST))
    broken = make_tiny_dataset(tmp_path / "broken", n_train=2, n_val=0, n_test=1)
    (broken / "img_dir" / "train" / "train01_000000.png").unlink()
    with pytest.raises(CtemError, match="fails validation.*train01_000000.png"):
        train(broken, tmp_path / "z", config=TrainConfig(epochs=1, **FAST))
    bad_label = make_tiny_dataset(tmp_path / "badlabel", n_train=2, n_val=0, n_test=1)
    from ctem.io.labels import write_label

    write_label(bad_label / "ann_dir" / "train" / "train01_000001.png", np.full((32, 48), 9, np.uint8))
    with pytest.raises(CtemError, match="train01_000001.png: label values \\[9\\]"):
        train(bad_label, tmp_path / "w", config=TrainConfig(epochs=1, validate=False, **FAST))


def test_torchrun_two_processes_on_cpu_write_one_checkpoint(dataset, tmp_path):
    script = tmp_path / "ctem_cli.py"
    script.write_text("import sys\nfrom ctem.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1", CI="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", str(script),
           "train", str(dataset), str(out), "--epochs", "1", "--batch-size", "2", "--size", "32x48",
           "--workers", "0", "--threads", "1", "--no-validate"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.pt", "train.json"]
    meta = json.loads((out / "train.json").read_text())
    assert meta["world_size"] == 2 and meta["epochs_done"] == 1
    assert meta["history"][0]["images"] == 8  # both processes' shares counted once
    _, ckpt = load_checkpoint(out / "checkpoint.pt")
    assert ckpt["epoch"] == 1


@pytest.mark.slow
def test_full_size_training_epoch(tmp_path):
    ds = make_tiny_dataset(tmp_path / "big", n_train=8, n_val=0, n_test=2, size=(540, 960))
    result = train(ds, tmp_path / "run", config=TrainConfig(epochs=1, batch_size=8, workers=2, validate=False))
    assert result.history[0]["images"] == 8


def test_numeric_options_are_checked_finite_and_in_range_by_name(dataset, tmp_path, capsys):
    """A bad number is one clean error naming its parameter (the option on the command line), before any work."""
    out = tmp_path / "bad"
    for args, message in (
        (["--seed", "-1"], "--seed must be >= 0, got -1"),
        (["--epochs", "0"], "--epochs must be >= 1, got 0"),
        (["--batch-size", "0"], "--batch-size must be >= 1, got 0"),
        (["--workers", "-1"], "--workers must be >= 0, got -1"),
        (["--threads", "0"], "--threads must be >= 1, got 0"),
        (["--size", "0x8"], "--size must be positive, got '0x8'"),
    ):
        capsys.readouterr()
        assert main(["train", str(dataset), str(out), *args]) == 1, args
        err = " ".join(capsys.readouterr().err.split())
        assert f"error: {message}" in err and err.count("error:") == 1, (args, err)
    assert not out.exists()
    for field, value, message in (("lr", float("nan"), "lr must be a finite number, got nan"),
                                  ("weight_decay", -1.0, "weight_decay must be >= 0, got -1"),
                                  ("class_weight_c", 1.0, "class_weight_c must be > 1, got 1"),
                                  ("size", (32,), r"size must be two numbers \(H, W\), got \(32,\)")):
        with pytest.raises(ParamError, match=f"^{message}$"):
            TrainConfig(**{field: value})
