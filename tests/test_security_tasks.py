"""Untrusted tasks, archives and names (issue 30): a task that names another collection's trial (re-signed with a
valid SHA-256), paths and links that climb out of the task, zip bombs, ``../`` and link members, too many members,
a manifest or ``--trial`` with ``..``. Each is refused in one ``error:`` line, exit 1, no traceback, nothing
written, inputs unchanged. The CLI runs in this process (``ctem.cli.main``) as a user would call it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import struct
import subprocess
import sys
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from ctem.cli import main
from ctem.io import archive
from ctem.io.labels import read_label

T0, T1 = "trial_000", "trial_001"
STEM = f"{T0}_000004"


def digest(root: Path) -> dict[str, str]:
    """Path -> sha1 of every file and link below ``root`` (what a refused command must leave as it was)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = "link:" + os.readlink(p)
        elif p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha1(p.read_bytes()).hexdigest()
    return out


def refused(capsys, *args: object, needles: tuple[str, ...] = ()) -> str:
    """Run ``ctem ARGS`` in-process: exit 1, one ``error:`` line on stderr naming ``needles``, no traceback."""
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 1, err
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def ctem_temporaries() -> set[str]:
    return {p.name for p in Path(tempfile.gettempdir()).iterdir()}


@pytest.fixture(autouse=True)
def private_tmp(tmp_path, monkeypatch) -> Path:
    """The temporary folders ctem makes (``tempfile``: an unpacked zip) go to a folder of this test's."""
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    return temp


@pytest.fixture(scope="module")
def made(tmp_path_factory, small_yard) -> dict[str, Path]:
    """The session's yard with labels (its ground truth) in trial_000, and a folder and a CVAT task of frames 4-5."""
    base = tmp_path_factory.mktemp("security_tasks")
    coll = base / "coll"
    shutil.copytree(small_yard, coll)
    trial = coll / "trials" / T0
    shutil.copytree(trial / "ground_truth", trial / "labels")
    assert main(["-q", "export-annotation", str(coll), str(base / "folder_task"), "--trial", T0, "--frames", "4-5",
                 "--format", "folder"]) == 0
    assert main(["-q", "export-annotation", str(coll), str(base / "task.zip"), "--trial", T0, "--frames", "4-5",
                 "--format", "cvat"]) == 0
    return {"coll": coll, "folder_task": base / "folder_task", "zip": base / "task.zip"}


@pytest.fixture()
def world(made, tmp_path) -> dict[str, Path]:
    """Copies: ``coll`` (imported into), ``other`` (a second collection beside it), ``task`` (a folder task)."""
    out = {"coll": tmp_path / "coll", "other": tmp_path / "other", "task": tmp_path / "task",
           "zip": tmp_path / "task.zip", "out": tmp_path / "out"}
    shutil.copytree(made["coll"], out["coll"])
    shutil.copytree(made["coll"], out["other"])
    shutil.copytree(made["folder_task"], out["task"])
    shutil.copy(made["zip"], out["zip"])
    out["out"].mkdir()
    return out


def resign(obj: dict) -> bytes:
    """``obj`` with a valid task id and SHA-256 digest, computed as the task format documents it (independently of
    ctem): what anyone who edits a task can do."""
    key = json.dumps([obj["recording"]["digest"], obj["trial"], [f["frame"] for f in obj["files"]], obj["format"],
                      obj["prelabel"]], separators=(",", ":"))
    obj = dict(obj, task_id=hashlib.sha256(key.encode()).hexdigest()[:12])
    obj.pop("digest", None)
    body = json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
    obj["digest"] = "sha256:" + hashlib.sha256(body).hexdigest()
    return json.dumps(obj, indent=2).encode()


def edit_task(task: Path, change) -> None:
    obj = json.loads((task / "task.json").read_text())
    change(obj)
    (task / "task.json").write_bytes(resign(obj))


class Unchanged:
    """Digests of the folders a refused command must leave as they were."""

    def __init__(self, *roots: Path):
        self.roots = roots
        self.before = [digest(r) for r in roots]
        self.temps = ctem_temporaries()

    def check(self) -> None:
        assert [digest(r) for r in self.roots] == self.before, "an input or collection changed"
        for r in self.roots:
            assert [p for p in r.rglob(".*tmp-*")] == [], "a temporary output was left"
        assert ctem_temporaries() <= self.temps, "a temporary folder (an unpacked zip) was left"


# --- tasks ------------------------------------------------------------------------------------------------------
def test_a_resigned_task_naming_another_collection_is_refused(world, capsys):
    """task.json names ../../other/trials/trial_000 and carries a valid SHA-256 again: the digest proves nothing,
    the trial is not a plain name, so nothing is read or written in either collection."""
    edit_task(world["task"], lambda o: o.update(trial=f"../../other/trials/{T0}"))
    keep = Unchanged(world["coll"], world["other"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"],
            needles=("task.json", "field trial", "../../other/trials", "not a plain name"))
    keep.check()


def test_a_resigned_task_of_a_trial_not_in_the_collection_is_refused(world, capsys):
    def change(o):
        o["trial"] = "trial_777"
        for f in o["files"]:  # even with every path renamed to match, as a careful forger would
            for key in ("image", "annotation"):
                f[key] = f[key].replace(T0, "trial_777")
    edit_task(world["task"], change)
    for sub in ("images", "masks"):
        for p in (world["task"] / sub).iterdir():
            p.rename(p.with_name(p.name.replace(T0, "trial_777")))
    keep = Unchanged(world["coll"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"], needles=("no trial 'trial_777'",))
    keep.check()


@pytest.mark.parametrize("key,value", [("image", "../../outside.png"), ("image", "/etc/passwd"),
                                       ("annotation", "masks/../../x.png"), ("annotation", f"masks\\{STEM}.png")])
def test_task_paths_that_climb_out_are_refused(world, capsys, key, value):
    (world["task"].parent / "outside.png").write_bytes((world["task"] / "images" / f"{STEM}.png").read_bytes())
    edit_task(world["task"], lambda o: o["files"][0].update({key: value}))
    keep = Unchanged(world["coll"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"], needles=("task.json", f"files/0/{key}"))
    keep.check()


def test_task_paths_of_another_frame_are_refused(world, capsys):
    """A path inside the task that is not where the layout keeps its frame (a mask of frame 5 sent to frame 4)."""
    edit_task(world["task"], lambda o: o["files"][0].update(annotation=f"masks/{T0}_000005.png"))
    keep = Unchanged(world["coll"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"],
            needles=("files/0/annotation", "not where a folder task keeps frame 4"))
    keep.check()


@pytest.mark.parametrize("which", ["images", "masks"])
def test_links_out_of_the_task_are_not_followed(world, capsys, which):
    secret = world["task"].parent / "secret.png"
    shutil.copy(world["task"] / which / f"{STEM}.png", secret)
    target = world["task"] / which / f"{STEM}.png"
    target.unlink()
    target.symlink_to(secret)
    keep = Unchanged(world["coll"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"],
            needles=(f"{which}/{STEM}.png", "symbolic link out of", "not followed"))
    keep.check()


def test_a_task_json_linked_from_outside_is_not_followed(world, capsys):
    """A task.json that is a link to another task's (outside the task folder) is not read."""
    outside = world["task"].parent / "elsewhere.json"
    (world["task"] / "task.json").rename(outside)
    (world["task"] / "task.json").symlink_to(outside)
    keep = Unchanged(world["coll"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"], needles=("task.json", "symbolic link out of"))
    keep.check()


def test_a_link_inside_the_task_is_followed(world, capsys):
    """A link to a regular file inside the task folder is followed (the task imports as the original would)."""
    masks = world["task"] / "masks"
    real = world["task"] / "kept.png"
    (masks / f"{STEM}.png").rename(real)
    (masks / f"{STEM}.png").symlink_to(real)
    assert main(["-q", "import-annotations", str(world["task"]), str(world["coll"])]) == 0, capsys.readouterr().err
    trial = world["coll"] / "trials" / T0
    assert np.array_equal(read_label(trial / "annotations" / "000004.png"), read_label(trial / "labels" / "000004.png"))


def test_a_fifo_in_the_task_is_refused_unopened(world, capsys):
    mask = world["task"] / "masks" / f"{STEM}.png"
    mask.unlink()
    os.mkfifo(mask)
    keep = Unchanged(world["coll"])
    refused(capsys, "import-annotations", world["task"], world["coll"], needles=(f"{STEM}.png", "not a regular file"))
    keep.check()


def test_a_frame_outside_the_recording_is_refused(world, capsys):
    def change(o):
        o["files"][0].update(frame=600, image=f"images/{T0}_000600.png", annotation=f"masks/{T0}_000600.png")
        o["recording"]["frames"] = 1000  # lies too, re-signed
    edit_task(world["task"], change)
    for sub in ("images", "masks"):
        (world["task"] / sub / f"{STEM}.png").rename(world["task"] / sub / f"{T0}_000600.png")
    keep = Unchanged(world["coll"], world["task"])
    refused(capsys, "import-annotations", world["task"], world["coll"], needles=("task.json",))
    keep.check()


# --- zips -------------------------------------------------------------------------------------------------------
def _zip_with(path: Path, base: Path, extra: list[tuple[zipfile.ZipInfo, bytes]]) -> Path:
    """The CVAT task ``base`` with the members ``extra`` added."""
    with zipfile.ZipFile(base) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            z.writestr(info, src.read(info))
        for info, data in extra:
            z.writestr(info, data)
    return path


def crc32_of_zeros(n: int) -> int:
    """CRC-32 of ``n`` zero bytes without reading them: a zero byte maps the CRC register linearly, so the map (a
    32x32 bit matrix, its columns from zlib itself) is raised to the n-th power by squaring."""
    mask = 0xFFFFFFFF

    def apply(mat: list[int], v: int) -> int:
        out, i = 0, 0
        while v:
            if v & 1:
                out ^= mat[i]
            v, i = v >> 1, i + 1
        return out

    mat = [~zlib.crc32(b"\0", ~(1 << i) & mask) & mask for i in range(32)]
    v = mask
    while n:
        if n & 1:
            v = apply(mat, v)
        mat = [apply(mat, c) for c in mat]
        n >>= 1
    return ~v & mask


def test_crc32_of_zeros_is_zlibs():
    for n in (0, 1, 7, 1000, 1 << 20):
        assert crc32_of_zeros(n) == zlib.crc32(bytes(n))


def zero_bomb(path: Path, name: str, size: int) -> Path:
    """A zip whose one deflated member unpacks to ``size`` zero bytes (a few MB on disk for GiBs): the deflate
    stream of one 16 MiB block repeated (each ends in a full flush, so the blocks are identical), CRC-32 right."""
    chunk = bytes(16 << 20)
    assert size % len(chunk) == 0
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    data = block * (size // len(chunk)) + c.flush(zlib.Z_FINISH)
    crc = crc32_of_zeros(size)
    raw = name.encode()
    local = struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0x21, crc, len(data), size, len(raw), 0) + raw
    central = struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0x21, crc, len(data), size, len(raw),
                          0, 0, 0, 0, 0o644 << 16, 0) + raw
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 1, 1, len(central), len(local) + len(data), 0)
    path.write_bytes(local + data + central + end)
    return path


@pytest.fixture(scope="module")
def bomb(tmp_path_factory) -> Path:
    return zero_bomb(tmp_path_factory.mktemp("bomb") / "bomb.zip", "SegmentationClass/x.png", 3 << 30)


def test_the_bomb_is_a_real_zip_of_3_gib(bomb):
    with zipfile.ZipFile(bomb) as z:
        (info,) = z.infolist()
        assert info.file_size == 3 << 30 and bomb.stat().st_size < 4 << 20
        with z.open(info) as f:
            assert f.read(1 << 20) == bytes(1 << 20)


def test_a_zip_bomb_is_refused_before_anything_is_unpacked(world, bomb, capsys, monkeypatch):
    created = []
    real_create = archive._create
    monkeypatch.setattr(archive, "_create", lambda target: created.append(target) or real_create(target))
    keep = Unchanged(world["coll"], bomb.parent)
    refused(capsys, "import-annotations", bomb, world["coll"], "--trial", T0, "--format", "cvat",
            needles=(str(bomb), "SegmentationClass/x.png", "3072.0 MiB", "not unpacked"))
    keep.check()
    assert created == []  # refused from the zip's directory: not one member was unpacked


def test_a_member_that_lies_about_its_size_stops_at_the_limit(tmp_path, capsys):
    """A member that declares 1 KiB but holds 1 MiB is cut off at the declared size while it is copied."""
    path = zero_bomb(tmp_path / "liar.zip", "labelmap.txt", 16 << 20)
    data = bytearray(path.read_bytes())
    # patch the declared sizes (local header offset 22, central directory entry offset 24) down to 1 KiB
    struct.pack_into("<I", data, 22, 1024)
    central = data.index(struct.pack("<I", 0x02014B50))
    struct.pack_into("<I", data, central + 24, 1024)
    path.write_bytes(bytes(data))
    out = tmp_path / "unpacked"
    out.mkdir()
    with pytest.raises(Exception) as e:
        archive.unpack_zip(path, out)
    assert type(e.value).__name__ == "CtemError"
    assert (out / "labelmap.txt").stat().st_size <= 1024


@pytest.mark.parametrize("name,needle", [("../x", "'../x'"), ("SegmentationClass/../../x.png", ".."),
                                         ("/tmp/abs.png", "absolute"), ("C:/x.png", "absolute"),
                                         ("a\\..\\x", "separator"), ("bad\x01name", "control")])
def test_a_member_that_climbs_out_is_refused(world, capsys, name, needle):
    z = _zip_with(world["out"] / "evil.zip", world["zip"], [(zipfile.ZipInfo(name), b"x")])
    keep = Unchanged(world["coll"], world["out"])
    refused(capsys, "import-annotations", z, world["coll"], needles=(str(z), "member name", needle))
    keep.check()
    assert not (world["out"].parent / "x").exists() and not Path("/tmp/abs.png").exists()


def test_a_symlink_member_is_refused(world, capsys):
    info = zipfile.ZipInfo("SegmentationClass/link.png")
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    z = _zip_with(world["out"] / "link.zip", world["zip"], [(info, b"/etc/passwd")])
    keep = Unchanged(world["coll"], world["out"])
    refused(capsys, "import-annotations", z, world["coll"], needles=("SegmentationClass/link.png", "symbolic link"))
    keep.check()


def _too_many(world, capsys, limit: int) -> None:
    extra = [(zipfile.ZipInfo(f"junk/{i}.txt"), b"") for i in range(limit)]
    z = _zip_with(world["out"] / "many.zip", world["zip"], extra)
    keep = Unchanged(world["coll"], world["out"])
    refused(capsys, "import-annotations", z, world["coll"], needles=(str(z), "members", f"limit of {limit}"))
    keep.check()


def test_too_many_members_are_refused(world, capsys, monkeypatch):
    monkeypatch.setattr(archive, "MAX_MEMBERS", 500)  # the stated limit itself: test_too_many_members_at_the_limit
    _too_many(world, capsys, 500)


@pytest.mark.slow
def test_too_many_members_at_the_limit(world, capsys):
    _too_many(world, capsys, archive.MAX_MEMBERS)


def test_a_member_twice_is_refused(world, capsys):
    z = _zip_with(world["out"] / "twice.zip", world["zip"], [(zipfile.ZipInfo("labelmap.txt"), b"soil:1,2,3::\n")])
    keep = Unchanged(world["coll"], world["out"])
    refused(capsys, "import-annotations", z, world["coll"], needles=("labelmap.txt", "twice"))
    keep.check()


def test_the_cvat_task_zip_still_imports(world, capsys):
    assert main(["-q", "import-annotations", str(world["zip"]), str(world["coll"])]) == 0, capsys.readouterr().err
    trial = world["coll"] / "trials" / T0
    for k in (4, 5):
        assert np.array_equal(read_label(trial / "annotations" / f"{k:06d}.png"),
                              read_label(trial / "labels" / f"{k:06d}.png"))


# --- names from options and manifests ---------------------------------------------------------------------------
@pytest.mark.parametrize("trial", [f"../../other/trials/{T0}", "..", f"{T0}/../{T1}", "/etc", "x\x00y"])
def test_a_trial_option_with_a_path_is_refused(world, capsys, trial):
    keep = Unchanged(world["coll"], world["other"], world["out"])
    refused(capsys, "export-annotation", world["coll"], world["out"] / "t.zip", "--trial", trial, "--frames", "4",
            needles=("trial id", "not a plain name"))
    refused(capsys, "propagate-labels", world["coll"], "--trial", trial, needles=("trial id", "not a plain name"))
    keep.check()


@pytest.mark.parametrize("trial", ["..", "../other", "a/b"])
def test_a_manifest_trial_with_a_path_is_refused(world, capsys, trial):
    src = world["out"] / "set"
    (src / "images").mkdir(parents=True)
    (src / "labels").mkdir()
    manifest = world["out"] / "manifest.csv"
    manifest.write_text(f"trial,source\n{trial},set\n")
    keep = Unchanged(world["coll"], world["out"])
    refused(capsys, "import-images", "--manifest", manifest, world["coll"],
            needles=(str(manifest), "line 2", "trial id"))
    keep.check()


# --- stale temporaries ------------------------------------------------------------------------------------------
def test_a_killed_exports_temporary_zip_is_cleaned_by_the_next_export(world, capsys):
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()  # a process id no longer alive: the killed export's
    stale = world["out"] / f".task.tmp-{p.pid}-0123abcd.zip"
    stale.write_bytes(b"PK half-written")
    assert main(["export-annotation", str(world["coll"]), str(world["out"] / "task.zip"), "--trial", T0,
                 "--frames", "4", "--format", "cvat"]) == 0
    assert not stale.exists()
    assert "interrupted run" in capsys.readouterr().err
    assert sorted(p.name for p in world["out"].iterdir()) == ["task.zip"]
