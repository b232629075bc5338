"""Training's data path: the uint8 geometry + batched torch arithmetic give the bytes of the numpy reference
(:func:`ctem.seg.augment.augment_pair` then :func:`normalize`), the in-memory split gives what disk gives, the
same seed gives the same weights whatever the workers and wherever the split lives, and the options of the
CUDA path (amp) are checked and recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from seg_fixtures import make_tiny_dataset
from torch.utils.data import default_collate

from ctem.cli import main
from ctem.io.schema import read_json
from ctem.seg.augment import (
    MEAN_RGB,
    STD_RGB,
    AugmentConfig,
    augment_pair,
    finish_batch,
    finish_pair,
    normalize,
    place_pair,
)
from ctem.seg.data import TrainSet, collate_train, open_dataset, to_network, training_items
from ctem.seg.memory_split import MIB, MemorySplit, plan_memory, split_bytes
from ctem.seg.train import TrainConfig, train
from ctem.stage import ParamError

FAST = dict(batch_size=4, threads=1, size=(32, 48), validate=False)


def _pair(h: int, w: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    label = rng.integers(0, 5, (h, w)).astype(np.uint8)
    label[: h // 4, : w // 4] = 255
    return image, label


def _finish(placed: list) -> torch.Tensor:
    """The arithmetic of placed pairs both ways (torch on the batch, table look-up per pair), held equal."""
    t = lambda v, dt: torch.tensor(v, dtype=dt)  # noqa: E731
    batched = finish_batch(torch.stack([torch.from_numpy(p.image) for p in placed]),
                           t([p.rows for p in placed], torch.int64), t([p.cols for p in placed], torch.int64),
                           t([p.flip for p in placed], torch.bool), t([p.brightness for p in placed], torch.float32))
    h, w = placed[0].label.shape
    looked_up = np.empty((len(placed), 3, h, w), np.float32)
    for p, out in zip(placed, looked_up, strict=True):
        finish_pair(p, out)
    np.testing.assert_array_equal(looked_up, batched.numpy())
    return batched


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("loader") / "ds", n_train=8, n_val=0, n_test=1, size=(40, 60))


def test_batched_augmentation_gives_the_numpy_references_bytes():
    """Crops, pads, both at once, flips: per-pair uint8 geometry + arithmetic (batched in torch, or looked up per
    pair) == augment_pair + normalize, bit for bit, with the same draws (the generator ends in the same state)."""
    image, label = _pair(40, 60)
    cfg = AugmentConfig()
    placed, reference, kinds = [], [], set()
    for i in range(40):
        ref_rng, rng = np.random.default_rng([3, 1, i]), np.random.default_rng([3, 1, i])
        img, lab = augment_pair(image, label, (32, 48), cfg, ref_rng)
        p = place_pair(image, label, (32, 48), cfg, rng)
        assert ref_rng.random() == rng.random()  # the same number of draws
        np.testing.assert_array_equal(p.label, lab)
        placed.append(p)
        reference.append(normalize(img))
        kinds.add((p.rows < 32, p.cols < 48, p.flip))
    assert {(False, False), (True, True)} <= {k[:2] for k in kinds} and {k[2] for k in kinds} == {False, True}
    out = _finish(placed)
    assert out.dtype == torch.float32 and out.shape == (40, 3, 32, 48)
    np.testing.assert_array_equal(out.numpy(), np.stack(reference))
    # without augmentation: the resize alone, no draw
    p = place_pair(image, label, (32, 48), None)
    np.testing.assert_array_equal(_finish([p])[0].numpy(), normalize(cv2_resize_area(image, 32, 48)))


def cv2_resize_area(image: np.ndarray, h: int, w: int) -> np.ndarray:
    import cv2

    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


def test_planted_flip_pad_and_brightness():
    """Planted inputs: flip maps (r, c) to (r, W-1-c); padding is 255 in the label and the fill (times the
    brightness) in the image, on the far side before the flip; the brightness factor is applied exactly."""
    h, w = 32, 48
    image, label = _pair(h, w, seed=1)
    flip = AugmentConfig(scale=(1.0, 1.0), hflip_probability=1.0, brightness=(1.0, 1.0))
    p = place_pair(image, label, (h, w), flip, np.random.default_rng(0))
    x = _finish([p])[0].numpy()
    for r, c in ((0, 0), (5, 7), (31, 47), (17, 1)):
        assert p.label[r, w - 1 - c] == label[r, c]
        expect = (image[r, c].astype(np.float32) - np.float32(MEAN_RGB)) / np.float32(STD_RGB)
        np.testing.assert_array_equal(x[:, r, w - 1 - c], expect)
    # scale 0.5: the content fills the top-left 16 x 24 quarter, the rest is padding
    b = 1.07
    pad = AugmentConfig(scale=(0.5, 0.5), hflip_probability=0.0, brightness=(b, b))
    p = place_pair(image, label, (h, w), pad, np.random.default_rng(0))
    assert (p.rows, p.cols, p.flip) == (16, 24, False)
    assert (p.label[16:] == 255).all() and (p.label[:, 24:] == 255).all()
    x = _finish([p])[0].numpy()
    fill = (np.clip(np.float32(MEAN_RGB) * np.float32(b), 0, 255) - np.float32(MEAN_RGB)) / np.float32(STD_RGB)
    np.testing.assert_array_equal(x[:, 20, 30], fill)
    np.testing.assert_array_equal(x[:, 3, 40], fill)
    small = cv2_resize_area(image, 16, 24)
    bright = np.clip(small[5, 6].astype(np.float32) * np.float32(b), 0, 255)
    np.testing.assert_array_equal(x[:, 5, 6], (bright - np.float32(MEAN_RGB)) / np.float32(STD_RGB))
    # flipped padding: the content ends at the right edge, the padded columns come first
    padflip = AugmentConfig(scale=(0.5, 0.5), hflip_probability=1.0, brightness=(1.0, 1.0))
    p = place_pair(image, label, (h, w), padflip, np.random.default_rng(0))
    assert (p.label[:16, :24] == 255).all() and (p.label[:16, 24:] != 255).any()
    x = _finish([p])[0].numpy()
    np.testing.assert_array_equal(x[:, 2, 0], np.zeros(3, np.float32))  # fill x 1 normalises to 0
    # brightness clips at 255
    white = np.full((h, w, 3), 250, np.uint8)
    bright_cfg = AugmentConfig(scale=(1.0, 1.0), hflip_probability=0.0, brightness=(1.1, 1.1))
    x = _finish([place_pair(white, label, (h, w), bright_cfg, np.random.default_rng(0))])[0].numpy()
    np.testing.assert_array_equal(x[:, 0, 0], (np.float32(255) - np.float32(MEAN_RGB)) / np.float32(STD_RGB))


def test_a_crop_keeps_the_training_sizes_scale_at_the_crops_cost():
    """With ``crop`` the pair is scaled for the training size and then cut to the crop: at scale 1 a crop of the
    native pair, pixel for pixel (the scale the network is evaluated at); the reference and the batched path stay
    equal; a training set yields crop-sized batches and evaluation is not cropped."""
    image, label = _pair(40, 60, seed=2)
    exact = AugmentConfig(scale=(1.0, 1.0), hflip_probability=0.0, brightness=(1.0, 1.0), crop=(16, 24))
    found = set()
    for i in range(20):
        p = place_pair(image, label, (40, 60), exact, np.random.default_rng([7, i]))
        assert p.label.shape == (16, 24) and (p.rows, p.cols) == (16, 24)
        hits = [(y, x) for y in range(25) for x in range(37) if np.array_equal(label[y:y + 16, x:x + 24], p.label)
                and np.array_equal(image[y:y + 16, x:x + 24], p.image)]
        assert hits, "a crop at scale 1 is a window of the native pair"
        found.add(hits[0])
    assert len(found) > 5  # the window moves from draw to draw
    cfg = AugmentConfig(crop=(24, 36))
    placed = []
    for i in range(80):
        ref_rng, rng = np.random.default_rng([5, i]), np.random.default_rng([5, i])
        img, lab = augment_pair(image, label, (40, 60), cfg, ref_rng)
        p = place_pair(image, label, (40, 60), cfg, rng)
        assert ref_rng.random() == rng.random() and lab.shape == (24, 36)
        np.testing.assert_array_equal(p.label, lab)
        np.testing.assert_array_equal(_finish([p])[0].numpy(), normalize(img))
        placed.append(p)
    assert any(p.rows < 24 for p in placed)  # below scale 0.6 the pair has fewer rows than the crop: padded
    assert _finish(placed).shape == (80, 3, 24, 36)


def test_training_with_a_crop_records_it_and_refuses_what_cannot_be(dataset, tmp_path, capsys):
    ds = open_dataset(dataset)
    items = training_items(ds.split("train"))
    batch = TrainSet(items, (32, 48), ds.classes, AugmentConfig(crop=(16, 24)), finish_here=True).__getitems__(
        [0, 1, 2])
    assert batch["image"].shape == (3, 3, 16, 24) and batch["label"].shape == (3, 16, 24)
    res = train(dataset, tmp_path / "run", config=TrainConfig(epochs=1, crop=(16, 24), **FAST))
    meta = read_json(res.out_dir / "train.json", "train")
    assert meta["config"]["crop"] == [16, 24] and meta["size"] == [32, 48]
    for crop, words in (("64x48", "larger than the training size"), ("16x24 --no-augment", "needs augment")):
        code = main(["train", str(dataset), str(tmp_path / "bad"), "--size", "32x48", "--epochs", "1",
                     "--crop", *crop.split()])
        err = capsys.readouterr().err
        assert code == 1 and err.count("error:") == 1 and "crop" in err and words in err and "Traceback" not in err
    assert not (tmp_path / "bad").exists()

def test_memory_split_gives_what_disk_gives(dataset):
    ds = open_dataset(dataset)
    items = training_items(ds.split("train"))
    items = items + items[:3]  # repeated pairs are decoded once
    mem = MemorySplit.load(items, ds.classes)
    assert len(mem) == len(items) and mem.shapes.shape == (8, 2) and mem.nbytes == 8 * 40 * 60 * 4
    assert split_bytes(items) == mem.nbytes and split_bytes(items, (10, 20)) == 8 * 10 * 20 * 4
    aug = AugmentConfig()
    disk = TrainSet(items, (32, 48), ds.classes, aug, seed=5)
    memory = TrainSet(items, (32, 48), ds.classes, aug, 5, mem)
    for key in (0, 3, 9, (2, 4), (7, 10)):
        a, b = disk[key], memory[key]
        for k in a:
            assert torch.equal(torch.as_tensor(a[k]), torch.as_tensor(b[k])), (key, k)
    assert not torch.equal(disk[(0, 1)]["image"], disk[(1, 1)]["image"])  # the epoch draws anew
    # the batch on the network's side: items collated and finished in torch == a batch built in place (in
    # threads), left uint8 or finished by look-up
    keys = [(2, i) for i in (0, 5, 9, 1)]
    x, y = to_network(default_collate([memory[k] for k in keys]))
    assert x.shape == (4, 3, 32, 48) and y.dtype == torch.int64 and set(y.unique().tolist()) <= {0, 1, 2, 3, 4, 5, 255}
    torch.set_num_threads(2)  # the batch's pairs in 2 threads
    looked_up = TrainSet(items, (32, 48), ds.classes, aug, 5, mem, finish_here=True)
    for built in (memory.__getitems__(keys), looked_up.__getitems__(keys), disk.__getitems__(keys)):
        bx, by = to_network(collate_train(built))
        assert torch.equal(bx, x) and torch.equal(by, y)
    assert looked_up.__getitems__(keys)["image"].dtype == torch.float32
    assert memory.__getitems__(keys)["image"].dtype == torch.uint8
    # no augmentation: the pairs are resized once at load, the same bytes as a resize per epoch
    small = MemorySplit.load(items, ds.classes, resize_to=(32, 48))
    assert small.nbytes == 8 * 32 * 48 * 4
    plain_disk, plain_mem = TrainSet(items, (32, 48), ds.classes, None), TrainSet(items, (32, 48), ds.classes, None,
                                                                                  memory=small)
    assert torch.equal(plain_disk[4]["image"], plain_mem[4]["image"])
    assert torch.equal(plain_disk[4]["label"], plain_mem[4]["label"])


def test_memory_plan_follows_the_budget(dataset):
    items = training_items(open_dataset(dataset).split("train"))
    need = 8 * 40 * 60 * 4
    plan = plan_memory(items, (32, 48), True, 1.0, 0)
    assert plan.in_memory and plan.bytes == need
    low = plan_memory(items, (32, 48), True, need / MIB * 0.99, 0)
    assert not low.in_memory and "exceeds memory_budget" in low.reason
    assert not plan_memory(items, (32, 48), True, 0, 0).in_memory
    assert plan_memory(items, (32, 48), False, need / MIB * 0.99, 0).in_memory  # held at the training size


def test_same_seed_same_weights_whatever_the_workers_and_the_memory(dataset, tmp_path):
    """Two epochs (so workers that outlive an epoch must see the next one): in memory with 0 and 1 worker and
    from disk give the same weights, bit for bit; train.json says where the split was."""
    runs = {}
    for name, extra in (("mem0", dict(workers=0)), ("mem1", dict(workers=1)), ("disk0", dict(workers=0,
                                                                                            memory_budget=0))):
        cfg = TrainConfig(epochs=2, seed=3, **FAST, **extra)
        runs[name] = train(dataset, tmp_path / name, config=cfg)
        meta = read_json(tmp_path / name / "train.json", "train")
        assert meta["loader"]["in_memory"] is (name != "disk0") and meta["loader"]["workers"] == extra["workers"]
    ref = runs["mem0"].model.state_dict()
    for name in ("mem1", "disk0"):
        assert runs[name].history[1]["loss"] == runs["mem0"].history[1]["loss"]
        for k, v in runs[name].model.state_dict().items():
            assert torch.equal(v, ref[k]), (name, k)


def test_default_workers_and_amp_round_trip(dataset, tmp_path):
    """workers unset: 0 with the split in memory on CPU, 2 from disk (recorded as run); amp and memory_budget
    go into train.json and back into the same TrainConfig."""
    assert TrainConfig().workers is None and TrainConfig().amp == "off"
    cfg = TrainConfig(epochs=1, **FAST)
    train(dataset, tmp_path / "auto", config=cfg)
    meta = read_json(tmp_path / "auto" / "train.json", "train")
    assert meta["config"]["workers"] == 0 and meta["loader"] == {**meta["loader"], "in_memory": True, "workers": 0}
    assert meta["config"]["amp"] == "off" and meta["config"]["memory_budget"] == 4096.0
    assert TrainConfig.from_json(meta["config"]) == TrainConfig(epochs=1, **{**FAST, "workers": 0})
    plan_only = TrainConfig(epochs=1, **FAST, memory_budget=0)
    from ctem.seg.memory_split import plan_data

    plan, workers = plan_data(plan_only, training_items(open_dataset(dataset).split("train")), torch.device("cpu"))
    assert not plan.in_memory and workers == 2
    gpu = TrainConfig(device="cuda", amp="fp16", memory_budget=512.0)
    assert TrainConfig.from_json(gpu.to_json()) == gpu


def test_amp_is_refused_off_cuda(dataset, tmp_path, capsys):
    for mode in ("bf16", "fp16"):
        with pytest.raises(ParamError, match=f"^amp {mode} needs a CUDA device"):
            TrainConfig(amp=mode)
    with pytest.raises(ParamError, match="amp must be one of off, bf16, fp16"):
        TrainConfig(amp="fp8", device="cuda")
    capsys.readouterr()
    assert main(["train", str(dataset), str(tmp_path / "x"), "--amp", "bf16", "--epochs", "1"]) == 1
    err = " ".join(capsys.readouterr().err.split())
    assert "error: --amp bf16 needs a CUDA device" in err
    assert not (tmp_path / "x").exists()
