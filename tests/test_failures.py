"""Bad input, hostile paths, full and read-only disks, concurrent writers: every failure is one line on stderr
that names the file or option at fault, exit code 1, no traceback, nothing under the final name, inputs
unchanged. Each case runs the real command in a subprocess, as a user would."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ENV = dict(os.environ, CI="1", OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")


def ctem(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ctem", *map(str, args)], capture_output=True, text=True,
                          env=ENV, cwd=cwd, timeout=timeout)


def digest(root: Path) -> dict[str, str]:
    """Path -> sha1 of every file below ``root`` (what a command must leave as it was)."""
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def assert_one_line_failure(r: subprocess.CompletedProcess, *needles: str) -> str:
    err = r.stderr.strip()
    lines = [line for line in err.splitlines() if line.strip()]
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def leftovers(folder: Path) -> list[Path]:
    """Hidden temporary outputs (``.NAME.tmp-PID-...``) below ``folder``."""
    return [p for p in folder.rglob(".*tmp-*")] if folder.exists() else []


@pytest.fixture(scope="module")
def work(tmp_path_factory, small_yard) -> dict[str, Path]:
    """The session's 3-trial yard (read only), a dataset and a property fit made from it."""
    base = tmp_path_factory.mktemp("failures")
    coll = small_yard
    r = ctem("-q", "build-splits", coll, base / "ds", "--label-source", "ground_truth", "--ratios", "0.34,0.33,0.33")
    assert r.returncode == 0, r.stderr
    r = ctem("-q", "fit-properties", coll, base / "props")
    assert r.returncode == 0, r.stderr
    blocker = base / "afile"
    blocker.write_text("not a folder")
    return {"base": base, "coll": coll, "ds": base / "ds", "props": base / "props", "file": blocker}


# (case id, arguments with {coll} {ds} {file} {out} placeholders, what the one line must name)
CASES = [
    ("synth-out-under-a-file", ["synth", "{file}/s", "--trials", "1", "--frames", "3", "--height", "90", "--width",
                                "160"], ["{file}"]),
    ("build-splits-out-under-a-file", ["build-splits", "{coll}", "{file}/ds", "--label-source", "ground_truth"],
     ["{file}"]),
    ("fit-properties-out-under-a-file", ["fit-properties", "{coll}", "{file}/props"], ["{file}"]),
    ("train-out-under-a-file", ["train", "{ds}", "{file}/run", "--epochs", "1"], ["{file}"]),
    ("benchmark-out-under-a-file", ["benchmark-models", "{ds}", "{file}/bench", "--models", "dabnet-lite",
                                    "--epochs", "1"], ["{file}"]),
    ("markup-in-path", ["synth", "{out}/x[/b]/yard", "--trials", "0"], ["--trials"]),
    ("markup-folder-draft", ["build-splits", "{out}/[draft]", "{out}/ds"], ["[draft]"]),
    ("markup-trial-id", ["propagate-labels", "{coll}", "--trial", "[red]"], ["[red]"]),
    ("ratios-nan", ["build-splits", "{coll}", "{out}/ds", "--ratios", "nan,0.5,0.5"], ["--ratios", "nan"]),
    ("synth-seed-negative", ["synth", "{out}/s", "--trials", "1", "--frames", "3", "--height", "90", "--width",
                             "160", "--seed", "-1"], ["--seed", "-1"]),
    ("synth-clock-offset-nan", ["synth", "{out}/s", "--trials", "1", "--frames", "3", "--height", "90", "--width",
                                "160", "--clock-offset", "nan"], ["--clock-offset", "nan"]),
    ("build-splits-seed-negative", ["build-splits", "{coll}", "{out}/ds", "--seed", "-1"], ["--seed", "-1"]),
    ("propagate-window-nan", ["propagate-labels", "{coll}", "--depth-tol", "nan"], ["--depth-tol"]),
    ("make-partial-seed-negative", ["make-partial", "{coll}", "--seed", "-1"], ["--seed", "-1"]),
    ("train-unknown-model", ["train", "{ds}", "{out}/run", "--model", "nosuch"], ["nosuch"]),
    ("predict-model-is-json", ["predict-properties", "{ds}", "{out}/maps", "--model", "{ds}/splits.json",
                               "--properties", "{props}/properties.json"], ["splits.json", "not a ctem checkpoint"]),
    ("evaluate-routes-out-exists", ["evaluate-routes", "{coll}", "--model", "{ds}/splits.json", "--properties",
                                    "{props}/properties.json", "--out", "{ds}"], ["{ds}", "already exists"]),
]


@pytest.mark.parametrize("case,args,needles", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line(work, tmp_path, case, args, needles):
    subst = {k: str(work[k]) for k in ("coll", "ds", "props", "file")} | {"out": str(tmp_path)}
    before = {k: digest(work[k]) for k in ("coll", "ds")}
    r = ctem(*(a.format(**subst) for a in args))
    assert_one_line_failure(r, *(n.format(**subst) for n in needles))
    assert {k: digest(work[k]) for k in ("coll", "ds")} == before, "an input changed"
    assert list(tmp_path.iterdir()) == [], f"left behind: {list(tmp_path.iterdir())}"
    assert leftovers(work["coll"]) == [] and leftovers(work["ds"]) == []


def test_image_only_trials_are_skipped_with_a_notice(work, tmp_path):
    """propagate-labels and fit-properties skip an image-only trial with a one-line notice; naming it with --trial
    is an error."""
    coll = tmp_path / "coll"
    shutil.copytree(work["coll"], coll)
    src = tmp_path / "imgs"
    (src / "images").mkdir(parents=True)
    (src / "labels").mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        Image.fromarray(rng.integers(0, 255, (40, 60, 3), np.uint8)).save(src / "images" / f"im{i}.png")
        Image.fromarray(rng.integers(0, 6, (40, 60), np.uint8)).save(src / "labels" / f"im{i}.png")
    assert ctem("-q", "import-images", src, coll, "--trial", "imgonly").returncode == 0
    r = ctem("propagate-labels", coll)
    assert r.returncode == 0, r.stderr
    assert "imgonly" in r.stderr and "image-only" in r.stderr and "Traceback" not in r.stderr
    r = ctem("propagate-labels", coll, "--trial", "imgonly")
    assert_one_line_failure(r, "imgonly", "image-only")
    r = ctem("fit-properties", coll, tmp_path / "props")
    assert "imgonly" in r.stderr and "recording not found" not in r.stderr and "Traceback" not in r.stderr


def test_nan_in_the_camera_matrix_names_the_file_and_value(work, tmp_path):
    import h5py

    coll = tmp_path / "coll"
    shutil.copytree(work["coll"], coll)
    rec = coll / "trials" / "trial_000" / "recording.h5"
    with h5py.File(rec, "r+") as f:
        K = np.array(f["camera"].attrs["K"], float)
        K[0, 0] = math.nan
        f["camera"].attrs["K"] = K
    before = digest(coll)
    r = ctem("propagate-labels", coll, "--trial", "trial_000", "--overwrite")
    line = assert_one_line_failure(r, str(rec), "K")
    assert "nan" in line.lower()
    assert digest(coll) == before


def test_duplicate_class_ids_name_the_file(work, tmp_path):
    coll = tmp_path / "coll"
    shutil.copytree(work["coll"], coll)
    path = coll / "classes.json"
    doc = json.loads(path.read_text())
    doc["classes"][1]["id"] = doc["classes"][0]["id"]
    path.write_text(json.dumps(doc))
    r = ctem("build-splits", coll, tmp_path / "ds", "--label-source", "ground_truth")
    assert_one_line_failure(r, str(path), "duplicate")
    assert not (tmp_path / "ds").exists()


def test_concurrent_writers_do_not_replace_each_other(work, tmp_path):
    """Two build-splits into one OUT, started 0.3 s apart without --overwrite: one wins, the other is refused,
    and OUT holds one whole dataset."""
    out = tmp_path / "same_out"
    cmd = [sys.executable, "-m", "ctem", "build-splits", str(work["coll"]), str(out), "--label-source",
           "ground_truth"]
    a = subprocess.Popen([*cmd, "--ratios", "0.34,0.33,0.33"], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, env=ENV)
    time.sleep(0.3)
    b = subprocess.Popen([*cmd, "--ratios", "0.4,0.3,0.3"], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, env=ENV)
    ra, rb = a.wait(120), b.wait(120)
    ea, eb = a.stderr.read(), b.stderr.read()
    assert sorted([ra, rb]) == [0, 1], (ra, ea, rb, eb)
    loser = ea if ra else eb
    assert "already exists" in loser or "appeared" in loser
    assert "Traceback" not in loser
    assert json.loads((out / "splits.json").read_text())
    assert leftovers(tmp_path) == []


def _stale_tmp(parent: Path, name: str) -> Path:
    """A temporary output as a killed run leaves it (its process id no longer alive)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    stale = parent / f".{name}.tmp-{p.pid}-0123abcd"
    stale.mkdir(parents=True)
    (stale / "half-written").write_text("x")
    return stale


def test_stale_temporary_outputs_are_cleaned_by_the_next_run(work, tmp_path):
    stale = _stale_tmp(tmp_path, "ds")
    r = ctem("build-splits", work["coll"], tmp_path / "ds", "--label-source", "ground_truth")
    assert r.returncode == 0, r.stderr
    assert not stale.exists()
    assert "interrupted run" in r.stderr and stale.name in r.stderr


def _mount(kind: str, target: Path, size: str = "1m") -> None:
    if kind == "tmpfs":
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "none", str(target)], check=True)
    else:
        src = target.parent / (target.name + "-src")
        src.mkdir()
        subprocess.run(["mount", "--bind", str(src), str(target)], check=True)
        subprocess.run(["mount", "-o", "remount,ro,bind", str(target)], check=True)


def _can_mount() -> str | None:
    if os.geteuid() != 0:
        return "mounting a tmpfs or a read-only bind mount needs root"
    probe = Path(f"/tmp/ctem-mount-probe-{os.getpid()}")
    probe.mkdir(exist_ok=True)
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "none", str(probe)], capture_output=True)
        if r.returncode:
            return f"mount is not permitted here: {r.stderr.decode().strip()}"
        subprocess.run(["umount", str(probe)])
        return None
    finally:
        with contextlib.suppress(OSError):
            probe.rmdir()


MOUNT_SKIP = _can_mount()

# (case, arguments, tmpfs size: small enough that the output cannot fit, large enough that writing starts)
DISK_CASES = [
    ("synth", ["synth", "{out}/s", "--trials", "1", "--frames", "6", "--height", "270", "--width", "480"], "1m"),
    ("build-splits", ["build-splits", "{coll}", "{out}/ds", "--label-source", "ground_truth", "--pack", "all"],
     "96k"),
    ("import-rgbd", ["import-rgbd", "{real}", "{out}/c", "--trial", "t", "--format", "7scenes"], "1m"),
]


@pytest.mark.skipif(MOUNT_SKIP is not None, reason=str(MOUNT_SKIP))
@pytest.mark.parametrize("kind", ["tmpfs", "readonly"])
@pytest.mark.parametrize("case,args,size", DISK_CASES, ids=[c[0] for c in DISK_CASES])
def test_full_or_read_only_disk(work, tmp_path, kind, case, args, size):
    real = Path(__file__).resolve().parents[2] / "shared" / "data" / "7scenes-redkitchen"
    if "{real}" in " ".join(args) and not real.is_dir():
        pytest.skip(f"real data absent: {real}")
    target = tmp_path / "mnt"
    target.mkdir()
    _mount(kind, target, size)
    try:
        before = digest(work["coll"])
        r = ctem(*(a.format(coll=work["coll"], out=target, real=real) for a in args))
        reason = "No space left on device" if kind == "tmpfs" else "Read-only file system"
        line = assert_one_line_failure(r, reason, str(target))
        assert "cannot write" in line
        assert digest(work["coll"]) == before
        assert [p.name for p in target.iterdir()] == [], list(target.iterdir())
    finally:
        subprocess.run(["umount", "-l", str(target)])


def test_propagate_labels_on_a_full_disk(work, tmp_path):
    """The collection itself lies on a small tmpfs that fills up while labels are written."""
    if MOUNT_SKIP is not None:
        pytest.skip(MOUNT_SKIP)
    target = tmp_path / "mnt"
    target.mkdir()
    skip = shutil.ignore_patterns("ground_truth")
    need = sum(p.stat().st_size for p in work["coll"].rglob("*") if p.is_file() and "ground_truth" not in p.parts)
    size_kb = need // 1024 + 512  # the collection and its folders fit; the labels and confidence maps will not
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "none", str(target)], check=True)
    try:
        coll = target / "coll"
        shutil.copytree(work["coll"], coll, ignore=skip)
        st = os.statvfs(target)  # leave 24 kB free: propagation starts writing, then the disk is full
        with open(target / "filler", "wb") as f:
            f.write(b"\0" * max(0, st.f_bavail * st.f_frsize - 24 * 1024))
        before = digest(coll)
        r = ctem("propagate-labels", coll)
        assert_one_line_failure(r, "No space left on device")
        assert digest(coll) == before
        assert leftovers(coll) == []
    finally:
        subprocess.run(["umount", "-l", str(target)])
