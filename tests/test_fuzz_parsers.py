"""Fuzzing the parsers of files from elsewhere (issue 30): frames.csv, mocap CSV (plain and OptiTrack Motive),
calibration.json, classes.json and PNG headers. A seeded mutator makes 1,000 variants of a valid file for each
(byte flips, insertions of hostile tokens such as ``1e400``, ``NaN``, NUL or 400 digits, deletions, truncations,
numbers replaced by absurd ones; for PNGs also IHDR sizes, depths and colour types with a fixed CRC). Each parser
is called in this process on every variant; only a CtemError (one line naming the file) may escape, no warning is
issued, each case is bounded in time (a hang fails instead of blocking the suite), and nothing is written beside
the input."""

from __future__ import annotations

import io
import os
import random
import re
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fuzz_tools import time_bound
from PIL import Image

from ctem.errors import CtemError

CASES = 1000
CASE_SECONDS = 10  # a bound per case, against hangs (each takes about a millisecond)
TOKENS = [b"1e400", b"-1e400", b"NaN", b"nan", b"Infinity", b"inf", b"-0", b"9" * 400, b"1" * 5000, b"\x00",
          b"\xff\xfe", b'"', b",", b"\n", b"\r", b"[", b"{", b"}", b"]", b"-", b".", b"e", b"#", b"\t", b" ",
          b"\xc3\x28", b"0", b"true", b"null", b'""', b"1e-400", b"123456789012345678901234567890", b"/" * 5000,
          b"../" * 3]
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
# a warning (numpy's overflow, Pillow's) would print lines beside the one error line: here it fails the case
pytestmark = pytest.mark.filterwarnings("error")


def mutate_text(data: bytes, rng: random.Random) -> bytes:
    """One to three random edits of ``data``."""
    b = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(6)
        i = rng.randrange(len(b) + 1) if b else 0
        if op == 0 and b:  # flip a byte
            b[min(i, len(b) - 1)] = rng.randrange(256)
        elif op == 1:  # insert a hostile token
            b[i:i] = rng.choice(TOKENS)
        elif op == 2 and b:  # delete a slice
            b[i:i + rng.randint(1, 20)] = b""
        elif op == 3:  # an absurd number for a number
            found = list(NUMBER.finditer(bytes(b)))
            if found:
                m = rng.choice(found)
                b[m.start():m.end()] = rng.choice(TOKENS[:9] + [b"0", b"-1", b"1e308", b"4294967296", b"1e-320"])
        elif op == 4:  # truncate
            del b[i:]
        else:  # duplicate a slice
            j = min(len(b), i + rng.randint(1, 40))
            b[j:j] = b[i:j]
    return bytes(b)


def _chunks(png: bytes) -> list[tuple[int, bytes, bytes]]:
    """(offset, type, data) of each chunk of a well-formed PNG."""
    out, k = [], 8
    while k + 8 <= len(png):
        n = struct.unpack(">I", png[k:k + 4])[0]
        out.append((k, png[k + 4:k + 8], png[k + 8:k + 8 + n]))
        k += 12 + n
    return out


def _fix_crcs(b: bytearray) -> None:
    k = 8
    while k + 12 <= len(b):
        n = struct.unpack(">I", b[k:k + 4])[0]
        if k + 12 + n > len(b):
            return
        b[k + 8 + n:k + 12 + n] = struct.pack(">I", zlib.crc32(bytes(b[k + 4:k + 8 + n])))
        k += 12 + n


def mutate_png(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    op = rng.randrange(6)
    if op == 0:  # IHDR width/height: zero, huge, just over the pixel limit, random
        sizes = [0, 1, 3, 7, 100_000, 2**31 - 1, 2**32 - 1, 10_001, 65_535, rng.randrange(1, 5000)]
        b[16:24] = struct.pack(">II", rng.choice(sizes), rng.choice(sizes))
        _fix_crcs(b)
    elif op == 1:  # bit depth, colour type, compression, filter, interlace
        k = 24 + rng.randrange(5)
        b[k] = rng.choice([0, 1, 2, 3, 4, 6, 8, 16, 255, rng.randrange(256)])
        _fix_crcs(b)
    elif op == 2:  # bytes anywhere, CRCs fixed half of the time (so that the decoder sees them)
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(8, len(b))] = rng.randrange(256)
        if rng.random() < 0.5:
            _fix_crcs(b)
    elif op == 3:  # truncated
        del b[rng.randrange(len(b)):]
    elif op == 4:  # a chunk's declared length
        k = rng.choice(_chunks(bytes(b)))[0]
        b[k:k + 4] = struct.pack(">I", rng.choice([0, 1, 2**31 - 1, 2**32 - 1, rng.randrange(1 << 20)]))
    else:  # text edits of the raw bytes
        b = bytearray(mutate_text(bytes(b), rng))
    return bytes(b)


def fuzz(tmp: Path, name: str, seed_bytes: bytes, parse: Callable[[Path], object],
         mutate: Callable[[bytes, random.Random], bytes], seed: int, extra: set[str] = frozenset()) -> dict[str, int]:
    """Run ``parse`` on CASES mutations of ``seed_bytes`` written to ``tmp / name``; return outcome counts. A
    failure (any exception but CtemError, an error message of several lines, a file written) fails the test."""
    rng = random.Random(seed)
    path = tmp / name
    path.write_bytes(seed_bytes)
    parse(path)  # the seed itself is valid
    counts = {"accepted": 0, "refused": 0}
    cwd = sorted(os.listdir("."))
    for case in range(CASES):
        data = mutate(seed_bytes, rng)
        path.write_bytes(data)
        try:
            with time_bound(CASE_SECONDS):
                parse(path)
            counts["accepted"] += 1
        except CtemError as e:
            counts["refused"] += 1
            msg = str(e)
            assert "\n" not in msg and "\r" not in msg, (case, msg[:300])
            assert len(msg) < 2000, (case, len(msg))
        except BaseException as e:  # noqa: BLE001 - the point of the test
            raise AssertionError(f"{name} case {case}: {type(e).__name__}: {str(e)[:200]!r} on {data[:200]!r}") \
                from e
        assert {p.name for p in tmp.iterdir()} == {name, *extra}, f"{name} case {case}: wrote beside the input"
    assert sorted(os.listdir(".")) == cwd
    assert counts["refused"] > 0  # the mutator reaches the checks
    return counts


@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    d = tmp_path / "in"
    d.mkdir()
    return d


def test_frames_csv(work):
    from ctem.io.importers.folder import read_frames_csv

    for sub in ("color", "depth"):
        (work / sub).mkdir()
        for k in range(3):
            (work / sub / f"{k}.png").write_bytes(b"x")
    seed = b"stamp,color,depth\n" + b"".join(f"{10 + 0.2 * k:.6f},color/{k}.png,depth/{k}.png\n".encode()
                                            for k in range(3))
    counts = fuzz(work, "frames.csv", seed, lambda p: read_frames_csv(p, work), mutate_text, 1,
                  extra={"color", "depth"})
    assert counts["accepted"] > 0


def _plain_mocap() -> bytes:
    rows = ["stamp,tx,ty,tz,qx,qy,qz,qw"]
    for k in range(6):
        t = 0.01 * k
        q = (0.0, 0.0, np.sin(t / 2), np.cos(t / 2))
        rows.append(",".join(f"{v:.6f}" for v in (10 + t, 0.1 * k, 0.0, 0.2, *q)))
    return ("\n".join(rows) + "\n").encode()


def _motive_mocap() -> bytes:
    head = ("Format Version,1.23,Take Name,t,Rotation Type,Quaternion,Length Units,Millimeters,"
            "Coordinate Space,Global\n\n")
    cols = ["Rotation"] * 4 + ["Position"] * 3
    text = head + ",Type," + ",".join(["Rigid Body"] * 7) + "\n,Name," + ",".join(["rover"] * 7) + "\n,ID," + \
        ",".join(["1"] * 7) + "\n,," + ",".join(cols) + "\nFrame,Time (Seconds),X,Y,Z,W,X,Y,Z\n"
    for k in range(6):
        t = k / 120
        text += f"{k},{t:.6f},0,0,{np.sin(t / 2):.6f},{np.cos(t / 2):.6f},{100 * k},0,200\n"
    return text.encode()


@pytest.mark.parametrize("kind", ["plain", "motive"])
def test_mocap_csv(work, kind):
    from ctem.io.importers.mocap_csv import read_pose_csv

    seed = _plain_mocap() if kind == "plain" else _motive_mocap()
    stamps, poses = read_pose_csv(_write(work / "seed.csv", seed))
    assert len(stamps) == 6 and poses.shape == (6, 7)
    (work / "seed.csv").unlink()
    counts = fuzz(work, "mocap.csv", seed, read_pose_csv, mutate_text, 2 if kind == "plain" else 3)
    assert counts["accepted"] > 0


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_calibration_json(work):
    from ctem.io.importers.calibration import read_calibration

    seed = (b'{"version": 1, "K": [[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]], "width": 640, "height": 480,\n'
            b' "depth_scale": 1000.0, "T_body_camera": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.8], [0, 0, 0, 1]],\n'
            b' "clock_offset": 0.02}\n')
    counts = fuzz(work, "calibration.json", seed, read_calibration, mutate_text, 4)
    assert counts["accepted"] > 0


def test_classes_json(work):
    from ctem.io.classes import ClassMap, default_ctem

    seed = io.BytesIO()
    default_ctem().save(work / "seed.json")
    seed = (work / "seed.json").read_bytes()
    (work / "seed.json").unlink()
    counts = fuzz(work, "classes.json", seed, ClassMap.load, mutate_text, 5)
    assert counts["accepted"] > 0


def _png(mode: str) -> bytes:
    rng = np.random.default_rng(0)
    shape = (6, 8, 3) if mode == "RGB" else (6, 8)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 6, shape, dtype=np.uint8), mode).save(buf, "PNG")
    return buf.getvalue()


@pytest.mark.parametrize("reader", ["label", "rgb", "size"])
def test_png_headers(work, reader):
    from ctem.io.inputs import image_size
    from ctem.io.labels import read_label, read_rgb

    parse = {"label": lambda p: read_label(p, (6, 8)), "rgb": read_rgb, "size": image_size}[reader]
    counts = fuzz(work, "frame.png", _png("RGB" if reader == "rgb" else "L"), parse, mutate_png,
                  {"label": 6, "rgb": 7, "size": 8}[reader])
    assert counts["accepted"] > 0
