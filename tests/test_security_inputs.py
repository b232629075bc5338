"""Absurd inputs through the command line (issue 30): images and recordings that declare absurd sizes, named pipes
where files are expected, numbers out of range, hostile checkpoints. Each is one ``error:`` line naming the file
(and what it declares), exit 1, no traceback, nothing written, the input unchanged; the declared size is refused
before anything is decoded or allocated (memory stays small), and a named pipe is never opened (no hang)."""

from __future__ import annotations

import hashlib
import io
import os
import resource
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import h5py
import numpy as np
import pytest
from import_fixtures import color_of, depth_of, pose_at, write_color, write_depth
from PIL import Image

from ctem.cli import main

ENV = dict(os.environ, CI="1", OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")


# --- helpers ----------------------------------------------------------------------------------------------------
def run(capsys, *args) -> tuple[int, str]:
    """``ctem -q ARGS`` in this process: (exit code, stderr)."""
    capsys.readouterr()
    code = main(["-q", *map(str, args)])
    return code, capsys.readouterr().err


def one_error_line(code: int, err: str, *needles: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 1, (code, err)
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def digest(root: Path) -> dict[str, str]:
    """Relative path -> sha1 of every regular file below ``root`` (pipes are listed, never opened)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_fifo():
            out[str(p.relative_to(root))] = "fifo"
        elif p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha1(p.read_bytes()).hexdigest()
    return out


def png_declaring(path: Path, width: int, height: int, mode: str = "L") -> Path:
    """A valid small PNG whose IHDR declares ``width`` x ``height`` (the chunk's CRC recomputed)."""
    buf = io.BytesIO()
    Image.fromarray(np.zeros((4, 4, 3) if mode == "RGB" else (4, 4), np.uint8), mode).save(buf, "PNG")
    b = bytearray(buf.getvalue())
    assert b[12:16] == b"IHDR"
    b[16:24] = struct.pack(">II", width, height)
    b[29:33] = struct.pack(">I", zlib.crc32(bytes(b[12:29])))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(b))
    return path


def one_trial(small_yard: Path, dst: Path, trial: str = "trial_000") -> Path:
    """A collection of one trial copied from the shared yard (which stays read only)."""
    (dst / "trials").mkdir(parents=True)
    shutil.copy(small_yard / "classes.json", dst / "classes.json")
    shutil.copytree(small_yard / "trials" / trial, dst / "trials" / trial)
    return dst


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --- pixels -------------------------------------------------------------------------------------------------------
def test_the_crafted_png_really_declares_its_size(tmp_path):
    """The fixture is what it claims: Pillow reads the declared size from the header (and refuses it itself)."""
    p = png_declaring(tmp_path / "big.png", 100_000, 100_000)
    with pytest.raises(Image.DecompressionBombError):
        Image.open(p)
    Image.MAX_IMAGE_PIXELS, before = None, Image.MAX_IMAGE_PIXELS
    try:
        with Image.open(p) as im:
            assert im.size == (100_000, 100_000)
    finally:
        Image.MAX_IMAGE_PIXELS = before


@pytest.mark.parametrize("which", ["image", "mask"])
def test_import_images_refuses_a_png_declaring_100000x100000(capsys, tmp_path, which):
    src = tmp_path / "set"
    write_color(src / "images" / "a.png", color_of(1))
    Image.fromarray(np.zeros((24, 32), np.uint8), "L").save(tmp_path / "mask.png")
    src.joinpath("labels").mkdir()
    shutil.copy(tmp_path / "mask.png", src / "labels" / "a.png")
    big = png_declaring(src / ("images" if which == "image" else "labels") / "a.png", 100_000, 100_000,
                        "RGB" if which == "image" else "L")
    before = digest(src)
    start = peak_rss_mb()
    code, err = run(capsys, "import-images", src, tmp_path / "coll", "--trial", "t")
    one_error_line(code, err, str(big), "100000x100000", "limit of 100 megapixels")
    assert peak_rss_mb() - start < 300  # refused from the header: 10 gigapixels were never allocated
    assert digest(src) == before
    assert not (tmp_path / "coll" / "trials" / "t").exists()


def test_import_annotations_refuses_a_png_declaring_100000x100000(capsys, tmp_path, small_yard):
    coll = one_trial(small_yard, tmp_path / "coll")
    shutil.rmtree(coll / "trials" / "trial_000" / "annotations")  # a trial not annotated yet
    before = digest(coll)
    big = png_declaring(tmp_path / "png" / "000001.png", 100_000, 100_000)
    code, err = run(capsys, "import-annotations", tmp_path / "png", coll, "--trial", "trial_000")
    one_error_line(code, err, str(big), "100000x100000")
    assert digest(coll) == before
    assert not (coll / "trials" / "trial_000" / "annotations").exists()


def test_propagate_labels_refuses_a_key_frame_declaring_100000x100000(capsys, tmp_path, small_yard):
    coll = one_trial(small_yard, tmp_path / "coll")
    key = png_declaring(coll / "trials" / "trial_000" / "annotations" / "000004.png", 100_000, 100_000)
    before = digest(coll)
    code, err = run(capsys, "propagate-labels", coll, "--trial", "trial_000")
    line = one_error_line(code, err, str(key), "100000x100000")
    assert "160x90" in line  # the frame size it must match
    assert digest(coll) == before


# --- special files ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("what", ["annotation", "recording"])
def test_a_named_pipe_is_refused_unopened(tmp_path, small_yard, what):
    """A FIFO where a file is expected: one line, at once (opening it would block until someone writes)."""
    coll = one_trial(small_yard, tmp_path / "coll")
    t = coll / "trials" / "trial_000"
    fifo = t / "annotations" / "000004.png" if what == "annotation" else t / "recording.h5"
    fifo.unlink()
    os.mkfifo(fifo)
    before = digest(coll)
    r = subprocess.run([sys.executable, "-m", "ctem", "-q", "propagate-labels", str(coll), "--trial", "trial_000"],
                       capture_output=True, text=True, env=ENV, timeout=120)
    one_error_line(r.returncode, r.stderr, str(fifo), "named pipe", "not a regular file")
    assert digest(coll) == before


@pytest.mark.parametrize("kind", ["device", "socket", "folder"])
def test_a_device_socket_or_folder_is_refused_by_every_input_reader(tmp_path, kind):
    import socket

    from ctem.errors import CtemError
    from ctem.io.csvfile import read_csv_rows
    from ctem.io.labels import read_label, read_rgb
    from ctem.io.recording import Recording
    from ctem.io.schema import read_json

    if kind == "device":
        path = Path("/dev/zero")  # endless: read whole, it would never end
    elif kind == "socket":
        path = tmp_path / "s.png"
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
    else:
        path = tmp_path / "d.png"
        path.mkdir()
    readers = [read_label, read_rgb, Recording, lambda p: read_json(p, "classes"), read_csv_rows]
    for read in readers:
        with pytest.raises(CtemError, match=f"{path}: .* (a device|a socket|a folder), not a regular file"):
            read(path)


# --- arrays -------------------------------------------------------------------------------------------------------
def _hostile_recording(src: Path, dst: Path, *, attrs_size: tuple[int, int] | None, frames_size: tuple[int, int],
                       n: int = 2) -> None:
    """A recording with ``src``'s attributes and poses whose frame datasets declare ``n`` frames of
    ``frames_size`` (H, W) (chunked, never written: a few kilobytes); ``attrs_size`` overrides the declared
    camera size."""
    H, W = frames_size
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        for k, v in a.attrs.items():
            b.attrs[k] = v
        cam = b.create_group("camera")
        for k, v in a["camera"].attrs.items():
            cam.attrs[k] = v
        if attrs_size is not None:
            cam.attrs["height"], cam.attrs["width"] = attrs_size
        cam.create_dataset("color", (n, H, W, 3), np.uint8, chunks=(1, 64, 64, 3), compression="gzip")
        cam.create_dataset("depth", (n, H, W), np.uint16, chunks=(1, 64, 64), compression="gzip")
        cam.create_dataset("stamp", data=np.arange(n) * 0.2)
        a.copy("mocap", b)


@pytest.mark.parametrize("case", ["attributes", "datasets"])
def test_a_recording_declaring_2x40000x40000x3_is_refused_before_reading(capsys, tmp_path, small_yard, case):
    """The issue's recording: 2x40000x40000x3 in a few kilobytes took 4.8 GB before failing. Declared by the camera
    attributes (over the pixel limit) or by the datasets alone (not the attributes' frame size)."""
    coll = one_trial(small_yard, tmp_path / "coll")
    rec = coll / "trials" / "trial_000" / "recording.h5"
    orig = tmp_path / "orig.h5"
    rec.rename(orig)
    _hostile_recording(orig, rec, attrs_size=(40_000, 40_000) if case == "attributes" else None,
                       frames_size=(40_000, 40_000))
    assert rec.stat().st_size < 200_000
    before = digest(coll)
    start = peak_rss_mb()
    code, err = run(capsys, "propagate-labels", coll, "--trial", "trial_000")
    needles = ("40000x40000", "limit of 100 megapixels") if case == "attributes" else \
        ("/camera/depth", "(2, 90, 160)", "declared shape (2, 40000, 40000)")
    one_error_line(code, err, str(rec), *needles)
    assert peak_rss_mb() - start < 300
    assert digest(coll) == before


def test_a_recording_declaring_ten_billion_stamps_is_refused_before_reading(capsys, tmp_path, small_yard):
    coll = one_trial(small_yard, tmp_path / "coll")
    rec = coll / "trials" / "trial_000" / "recording.h5"
    with h5py.File(rec, "r+") as f:
        del f["mocap/stamp"]
        f["mocap"].create_dataset("stamp", (10**10,), np.float64, chunks=(1 << 16,))
    start = peak_rss_mb()
    code, err = run(capsys, "propagate-labels", coll, "--trial", "trial_000")
    one_error_line(code, err, str(rec), "/mocap/stamp", "declared shape (10000000000,)", "limit of 2 GiB")
    assert peak_rss_mb() - start < 300


@pytest.mark.parametrize("case", ["external-link", "external-group", "external-storage"])
def test_a_recording_never_reads_data_from_another_file(capsys, tmp_path, small_yard, case):
    """A link to another file, or a dataset stored in a raw file beside it, would let a recording read any file
    of the machine (a named pipe, /dev/zero, a file outside the input): refused, naming the dataset."""
    coll = one_trial(small_yard, tmp_path / "coll")
    rec = coll / "trials" / "trial_000" / "recording.h5"
    other = tmp_path / "other.h5"
    with h5py.File(rec, "r") as f, h5py.File(other, "w") as o:
        f.copy("mocap", o)
        f.copy("camera", o)
        stamps = f["camera/stamp"][()]
    with h5py.File(rec, "r+") as f:
        if case == "external-link":
            del f["mocap/stamp"]
            f["mocap/stamp"] = h5py.ExternalLink(str(other), "/mocap/stamp")
            needle = "/mocap/stamp is a link to another file"
        elif case == "external-group":
            del f["mocap"]
            f["mocap"] = h5py.ExternalLink(str(other), "/mocap")
            needle = "/mocap is a link to another file"
        else:
            raw = tmp_path / "stamps.bin"
            raw.write_bytes(stamps.astype("<f8").tobytes())
            del f["camera/stamp"]
            f["camera"].create_dataset("stamp", stamps.shape, "<f8", external=[(str(raw), 0, raw.stat().st_size)])
            needle = "/camera/stamp keeps its data outside the file"
    before = digest(coll)
    code, err = run(capsys, "propagate-labels", coll, "--trial", "trial_000")
    one_error_line(code, err, str(rec), needle)
    assert digest(coll) == before


# --- numbers ------------------------------------------------------------------------------------------------------
def _folder_source(root: Path, n: int = 3) -> Path:
    """A generic RGB-D folder of ``n`` frames (stamps in nanoseconds in the names) with a plain mocap CSV."""
    for k in range(n):
        ns = int(round((10.0 + 0.2 * k) * 1e9))
        write_color(root / "color" / f"color_{ns}.png", color_of(k))
        write_depth(root / "depth" / f"depth_{ns}.png", depth_of(k))
    t = np.round(np.arange(9.5, 11.0, 1 / 50), 6)
    p = pose_at(t)
    rows = ["stamp,tx,ty,tz,qx,qy,qz,qw"] + [",".join(f"{v:.9f}" for v in (t[i], *p[i])) for i in range(len(t))]
    (root / "mocap.csv").write_text("\n".join(rows) + "\n")
    (root / "calibration.json").write_text('{"version": 1, "K": [[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]], '
                                           '"depth_scale": 1000.0}\n')
    return root


@pytest.mark.parametrize("value", ["1e400", "-1e400", "NaN", "Infinity", "1e300"])
def test_a_calibration_with_an_absurd_depth_scale_is_refused(capsys, tmp_path, value):
    src = _folder_source(tmp_path / "rig")
    args = ("import-rgbd", src, tmp_path / "coll", "--format", "folder", "--stamp-unit", "ns")
    code, err = run(capsys, *args, "--trial", "ok")
    assert code == 0, err  # the source is good but for the number
    calib = src / "calibration.json"
    calib.write_text(calib.read_text().replace("1000.0", value))
    before = digest(src)
    code, err = run(capsys, *args, "--trial", "bad")
    one_error_line(code, err, str(calib), "depth_scale")
    assert digest(src) == before
    assert not (tmp_path / "coll" / "trials" / "bad").exists()


def test_a_frames_csv_with_an_infinite_stamp_is_refused(capsys, tmp_path):
    src = _folder_source(tmp_path / "rig")
    names = sorted(p.name for p in (src / "color").iterdir()), sorted(p.name for p in (src / "depth").iterdir())
    rows = [f"{10 + 0.2 * k:.6f},color/{c},depth/{d}" for k, (c, d) in enumerate(zip(*names, strict=True))]
    rows[1] = f"1e400,color/{names[0][1]},depth/{names[1][1]}"
    (src / "frames.csv").write_text("stamp,color,depth\n" + "\n".join(rows) + "\n")
    code, err = run(capsys, "import-rgbd", src, tmp_path / "coll", "--trial", "t", "--format", "folder")
    one_error_line(code, err, str(src / "frames.csv"), "line 3", "not a finite number")


def test_a_frame_range_is_checked_before_it_is_expanded(capsys, tmp_path, small_yard):
    start = peak_rss_mb()
    code, err = run(capsys, "export-annotation", small_yard, tmp_path / "task.zip", "--trial", "trial_000",
                    "--frames", "0-3000000000", "--format", "cvat")
    one_error_line(code, err, "--frames", "3000000000", "frames 0..11")
    assert peak_rss_mb() - start < 300  # three billion frames were never listed
    assert not (tmp_path / "task.zip").exists()


def test_synth_refuses_a_frame_size_over_its_limit(capsys, tmp_path):
    code, err = run(capsys, "synth", tmp_path / "coll", "--height", "100000", "--width", "100000")
    one_error_line(code, err, "--height", "100000 x width 100000", "4096 x 4096")
    assert not (tmp_path / "coll").exists()


# --- checkpoints --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def props(tmp_path_factory, small_yard) -> Path:
    out = tmp_path_factory.mktemp("props") / "p"
    assert main(["-q", "fit-properties", str(small_yard), str(out)]) == 0
    return out / "properties.json"


def _checkpoint(path: Path, case: str, classes: list[str]) -> Path:
    import torch

    from ctem.seg.config import TrainConfig
    from ctem.seg.models import build
    from ctem.seg.train import CHECKPOINT_FORMAT

    model = build("enet", len(classes))
    ckpt = {"format": CHECKPOINT_FORMAT, "version": 1, "model": "enet", "options": {}, "num_classes": len(classes),
            "class_names": classes, "size": [64, 96], "config": TrainConfig(model="enet").to_json(),
            "model_state": model.state_dict()}
    if case == "no-config":
        del ckpt["config"]
    elif case == "other-keys":
        ckpt["model_state"] = {"encoder.weight": torch.zeros(3, 3), "head.bias": torch.zeros(3)}
    elif case == "other-architecture":
        ckpt["model_state"] = build("cgnet", len(classes)).state_dict()
    elif case == "code":  # a pickle that would run code if loaded without weights_only
        ckpt["history"] = _Evil()
    torch.save(ckpt, path)
    if case == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif case == "garbage":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return path


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch ran-code",))


@pytest.mark.parametrize("case, needles", [
    ("no-config", ["missing field(s) config"]),
    ("other-keys", ["missing keys", "unexpected keys encoder.weight, head.bias", "enet"]),
    ("other-architecture", ["missing keys", "unexpected keys", "more"]),
    ("truncated", ["not a ctem checkpoint"]),
    ("garbage", ["not a ctem checkpoint"]),
    ("code", ["not a ctem checkpoint"]),
])
def test_a_hostile_checkpoint_is_one_line_naming_the_file(capsys, tmp_path, small_yard, props, case, needles,
                                                          monkeypatch):
    from ctem.io.classes import ClassMap

    monkeypatch.chdir(tmp_path)
    names = ClassMap.load(small_yard / "classes.json").names
    ckpt = _checkpoint(tmp_path / "checkpoint.pt", case, names)
    code, err = run(capsys, "predict-properties", small_yard, tmp_path / "maps", "--model", ckpt, "--properties",
                    props, "--trial", "trial_000", "--every", "6", "--pictures", "0")
    line = one_error_line(code, err, str(ckpt), *needles)
    assert len(line) < 450  # a few keys named, the rest counted
    assert not (tmp_path / "maps").exists()
    assert not (tmp_path / "ran-code").exists()


def test_a_checkpoint_without_its_optimiser_state_cannot_be_resumed_and_says_why(tmp_path):
    """Resuming (``ctem train --resume``) from a checkpoint of weights alone: one line naming the file and what
    is missing, not a KeyError."""
    from ctem.errors import CtemError
    from ctem.seg.checkpoint import check_resumable

    path = tmp_path / "checkpoint.pt"
    with pytest.raises(CtemError, match=r"checkpoint.pt: cannot resume: missing field\(s\) optimizer_state, "
                                        r"scheduler_state"):
        check_resumable({"model_state": {}, "history": [], "epoch": 3}, path)
    check_resumable({"optimizer_state": {}, "scheduler_state": {}, "history": [], "epoch": 3}, path)
