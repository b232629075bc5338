"""Fuzzing the parsers of untrusted annotation input (issue 30): task.json, LabelMe JSON and CVAT zips, 1,000
seeded mutations each (bytes flipped, spliced, cut; JSON values replaced by hostile ones and the task re-signed
so that the checks past its digest are reached), called in this process. Each case must end in a value or in a
:class:`~ctem.errors.CtemError` (never another exception), within a per-case time bound, writing nothing outside
its output folder."""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import random
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fuzz_tools import time_bound

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.archive import unpack_zip
from ctem.io.exporters.task import Task
from ctem.io.importers.annotations import import_annotations
from ctem.io.importers.annotations_decode import decode_labelme
from ctem.io.importers.annotations_task import task_items
from ctem.io.layout import Collection

CASES = 1000
CASE_SECONDS = 10
"""Bound of one case (a hang fails the test; a case takes milliseconds)."""
T0 = "trial_000"
HOSTILE: list[Any] = [None, True, False, -1, 0, 2**64, -(2**63), 1e308, -1e-308, "", "../x", "../../other/trials/t",
                      "/etc/passwd", "C:\\x", "a\x00b", "x" * 300, [], {}, [[1, 2], [3, 4]], [[1e9, -1e9]] * 3,
                      {"a": [1]}, "trial_000", "JPEGImages/../../x.png", "sha256:" + "0" * 64, [None] * 4]
TOKENS = [b'"../"', b"NaN", b"Infinity", b"1e999", b"[" * 3000, b"{" * 3000, b"-1", b"9" * 5000, b"null", b"{}",
          b"\x00", b"\xff\xfe", b'"\\u0000"', b"PK\x03\x04", b"\x89PNG\r\n\x1a\n"]


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(6)
        at = rng.randrange(len(b) + 1) if b else 0
        if op == 0 and b:  # flip bits
            b[min(at, len(b) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1:  # random bytes in
            b[at:at] = rng.randbytes(rng.randint(1, 16))
        elif op == 2:  # a span out
            del b[at:at + rng.randint(1, 64)]
        elif op == 3 and b:  # a span twice
            end = min(len(b), at + rng.randint(1, 256))
            b[at:at] = b[at:end]
        elif op == 4:  # cut off
            b = b[:at]
        else:  # a hostile token in
            b[at:at] = rng.choice(TOKENS)
    return bytes(b)


def _nodes(obj: Any, path: tuple = ()) -> Iterator[tuple]:
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _nodes(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:20]):
            yield from _nodes(v, (*path, i))


def mutate_json(obj: Any, rng: random.Random) -> Any:
    """A copy of ``obj`` with one to three nodes replaced by hostile values, deleted, or nested deep."""
    obj = copy.deepcopy(obj)
    for _ in range(rng.randint(1, 3)):
        path = rng.choice([p for p in _nodes(obj) if p])
        parent = obj
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = rng.randrange(4)
        if op == 0 and isinstance(parent, dict):
            del parent[key]
        elif op == 1:
            value: Any = rng.choice(HOSTILE)
            for _ in range(rng.choice([0, 0, 1, 50])):
                value = [value]
            parent[key] = value
        elif op == 2 and isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
            parent[key] = rng.choice([parent[key] + 1, -parent[key], parent[key] * 1000, 10**30])
        else:
            parent[key] = rng.choice(HOSTILE)
    return obj


def resign(obj: Any) -> Any:
    """``obj`` (a task.json, maybe mutated) with its task id and digest computed again, where it still has the
    fields they are made of: what anyone who edits a task can do."""
    with contextlib.suppress(Exception):
        key = json.dumps([obj["recording"]["digest"], obj["trial"], [f["frame"] for f in obj["files"]],
                          obj["format"], obj["prelabel"]], separators=(",", ":"))
        obj["task_id"] = hashlib.sha256(key.encode()).hexdigest()[:12]
    with contextlib.suppress(Exception):
        body = {k: v for k, v in obj.items() if k != "digest"}
        obj["digest"] = "sha256:" + hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"))
                                                   .encode()).hexdigest()
    return obj


def snapshot(root: Path, skip: Path | None = None) -> set[str]:
    """Every path below ``root`` but those below ``skip`` (the output folder)."""
    return {str(p) for p in root.rglob("*") if skip is None or not p.is_relative_to(skip)}


def run_cases(name: str, make: Callable[[random.Random], bytes], parse: Callable[[Path, Path], Any],
              sandbox: Path, seed: int) -> dict[str, int]:
    """``CASES`` cases: ``make(rng)`` gives the bytes of the input, ``parse(input, out)`` parses it with ``out``
    as its (empty) output folder. Returns how many cases ended how."""
    rng = random.Random(seed)
    outcomes = {"ok": 0, "refused": 0}
    temp = Path(tempfile.gettempdir())  # the test's own (fixture private_tmp): what ctem unpacks into
    src, out = sandbox / name, sandbox / "out"
    for case in range(CASES):
        if not out.is_dir() or any(out.iterdir()):  # a fresh output folder (only where the last case wrote)
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
        src.write_bytes(make(rng))
        before = snapshot(sandbox, out)
        try:
            with time_bound(CASE_SECONDS):
                parse(src, out)
            outcomes["ok"] += 1
        except CtemError as e:
            assert "\n" not in str(e).strip(), f"case {case}: a message of several lines: {e}"
            outcomes["refused"] += 1
        except Exception as e:  # noqa: BLE001 (what the test is about)
            pytest.fail(f"{name} case {case} (seed {seed}): {type(e).__name__}: {e}")
        assert snapshot(sandbox, out) == before, f"{name} case {case}: written outside its output folder"
        assert not any(temp.iterdir()), f"{name} case {case}: a temporary folder was left: {list(temp.iterdir())}"
    return outcomes


@pytest.fixture(autouse=True)
def private_tmp(tmp_path, monkeypatch) -> Path:
    """The temporary folders ctem makes (``tempfile``) go to a folder of this test's, which must stay empty."""
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    return temp


@pytest.fixture(scope="module")
def made(tmp_path_factory, small_yard) -> dict[str, Any]:
    """The session's yard with labels in trial_000, and a folder, a LabelMe and a CVAT task of frames 4-5."""
    base = tmp_path_factory.mktemp("fuzz_tasks")
    coll = base / "coll"
    shutil.copytree(small_yard, coll)
    trial = coll / "trials" / T0
    shutil.copytree(trial / "ground_truth", trial / "labels")
    for fmt, out in (("folder", "folder_task"), ("labelme", "labelme_task"), ("cvat", "task.zip")):
        assert main(["-q", "export-annotation", str(coll), str(base / out), "--trial", T0, "--frames", "4-5",
                     "--format", fmt]) == 0
    c = Collection.open(coll)
    task = json.loads((base / "folder_task" / "task.json").read_text())
    shape = (task["recording"]["height"], task["recording"]["width"])
    return {"base": base, "coll": coll, "classes": c.classes, "task": task, "shape": shape,
            "labelme": base / "labelme_task", "zip": base / "task.zip"}


def test_fuzz_task_json(made, tmp_path):
    """task.json: bytes mutated, or values replaced and the task re-signed; read, then (where it is still read)
    its files listed and decoded as an import does."""
    valid = made["task"]
    text = json.dumps(valid, indent=2).encode()
    task_dir = made["base"] / "folder_task"

    def make(rng: random.Random) -> bytes:
        if rng.random() < 0.3:
            return mutate_bytes(text, rng)
        return json.dumps(resign(mutate_json(valid, rng)), indent=2).encode()

    def parse(src: Path, out: Path) -> None:
        task = Task.read(src)
        for _path, _entry, decode in task_items(task_dir, task, made["classes"], str):
            decode(made["shape"])

    outcomes = run_cases("task.json", make, parse, tmp_path, seed=1)
    assert outcomes["refused"] >= CASES // 2 and outcomes["ok"] >= 1, outcomes  # both paths were exercised


def test_fuzz_labelme_json(made, tmp_path):
    """LabelMe files: bytes mutated, or values replaced; decoded as a task's and as a plain import's."""
    path = made["labelme"] / f"{T0}_000004.json"
    valid = json.loads(path.read_text())
    text = path.read_bytes()
    names = {c["name"]: int(c["id"]) for c in made["task"]["classes"]}

    def make(rng: random.Random) -> bytes:
        if rng.random() < 0.4:
            return mutate_bytes(text, rng)
        return json.dumps(mutate_json(valid, rng)).encode()

    def parse(src: Path, out: Path) -> None:
        label = decode_labelme(src, made["classes"], None, made["shape"], names, image=f"{T0}_000004.png")
        assert label.shape == made["shape"]
        decode_labelme(src, made["classes"], None, made["shape"])

    outcomes = run_cases("x.json", make, parse, tmp_path, seed=2)
    assert outcomes["refused"] >= CASES // 4 and outcomes["ok"] >= CASES // 20, outcomes


def test_fuzz_cvat_zip(made, tmp_path):
    """CVAT task zips: the zip's bytes mutated, or one member's (labelmap.txt, a mask, task.json, a name) and the
    zip written again; unpacked into the case's output folder (nothing may land beside it), then its task read and
    its masks decoded. Every 50th case is imported whole into a copy of the collection."""
    with zipfile.ZipFile(made["zip"]) as z:
        members = [(i, z.read(i)) for i in z.infolist()]
    raw = made["zip"].read_bytes()
    coll = tmp_path / "coll"
    shutil.copytree(made["coll"], coll)
    sandbox = tmp_path / "cases"
    sandbox.mkdir()
    state = {"n": 0}

    def make(rng: random.Random) -> bytes:
        if rng.random() < 0.3:
            return mutate_bytes(raw, rng)
        import io

        buf = io.BytesIO()
        k = rng.randrange(len(members))
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for j, (info, data) in enumerate(members):
                name = info.filename
                if j == k:
                    if rng.random() < 0.2:
                        name = rng.choice(["../x.png", "/abs", "a/../../b", "SegmentationClass/\x01.png",
                                           f"SegmentationClass/{T0}_000009.png", "labelmap.txt"])
                    elif info.filename == "task.json" and rng.random() < 0.7:
                        data = json.dumps(resign(mutate_json(json.loads(data), rng))).encode()
                    else:
                        data = mutate_bytes(data, rng)
                z.writestr(zipfile.ZipInfo(name, info.date_time), data)
        return buf.getvalue()

    def parse(src: Path, out: Path) -> None:
        unpack_zip(src, out)
        task = Task.read(out / "task.json")
        for _path, _entry, decode in task_items(out, task, made["classes"], str):
            decode(made["shape"])
        state["n"] += 1
        if state["n"] % 50 == 0:
            import_annotations(src, coll, overwrite=True)

    before = snapshot(tmp_path, sandbox)
    outcomes = run_cases("task.zip", make, parse, sandbox, seed=3)
    assert outcomes["refused"] >= CASES // 2 and outcomes["ok"] >= 1, outcomes
    after = snapshot(tmp_path, sandbox)
    assert {p for p in after ^ before if "/annotations" not in p} == set(), "written outside the collection"
