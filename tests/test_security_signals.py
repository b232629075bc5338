"""Ctrl-C and kill: SIGINT and SIGTERM at any point of a command (start-up included) end in ``error:
interrupted`` and exit 130 or 143, with every temporary output removed and the outputs as they were; and an error
met while progress bars are on screen is the only line printed (no bar's last frame before it).

The commands run as a user runs them: a subprocess, progress bars on (no ``-q``, ``CI`` unset), stderr a pipe.
The signal is sent once the command's temporary output exists (so it lands mid-work, while there is something to
clean up), or, for start-up, as soon as ctem's handlers are in place."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SMALL_YARD
from test_failures import digest, leftovers

ENV = {k: v for k, v in os.environ.items() if k != "CI"} | {"OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore",
                                                            "COLUMNS": "100"}


def start(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ctem", *map(str, args)], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for_temporary(p: subprocess.Popen, folder: Path, timeout: float = 120) -> bool:
    """Wait until a hidden temporary output exists below ``folder`` (True), or the command has ended (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if p.poll() is not None:
            return False
        if leftovers(folder):
            return True
        time.sleep(0.01)
    raise AssertionError(f"no temporary output appeared below {folder} in {timeout} s")


def assert_interrupted(p: subprocess.Popen, sig: int) -> None:
    out, err = p.communicate(timeout=120)
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, err
    assert p.returncode == 128 + sig, (p.returncode, err)
    assert lines == ["error: interrupted"], err


@pytest.fixture(scope="module")
def yard(tmp_path_factory, small_yard) -> Path:
    """The session's small yard with propagated labels (read only here: each case works on a copy)."""
    base = tmp_path_factory.mktemp("signals") / "coll"
    shutil.copytree(small_yard, base)
    r = subprocess.run([sys.executable, "-m", "ctem", "-q", "propagate-labels", str(base)], env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return base


CASES = {
    # name: (command arguments with {coll} and {out}, where its temporaries appear)
    "synth": (["synth", "{out}", *SMALL_YARD], "parent"),
    "propagate-labels": (["propagate-labels", "{coll}", "--overwrite", "--workers", "2"], "coll"),
    "make-partial": (["make-partial", "{coll}", "--source", "ground_truth"], "coll"),
    "build-splits": (["build-splits", "{coll}", "{out}"], "parent"),
}


@pytest.fixture(scope="module")
def finished(tmp_path_factory, yard):
    """name -> (collection, output) digests after the case's command ran uninterrupted: what a signal that comes
    after the last rename (too late to stop anything) leaves."""
    cache: dict[str, tuple[dict, dict | None]] = {}

    def get(name: str):
        if name not in cache:
            base = tmp_path_factory.mktemp(f"finished-{name}")
            coll, out = base / "coll", base / "out" / "result"
            shutil.copytree(yard, coll)
            out.parent.mkdir()
            r = subprocess.run([sys.executable, "-m", "ctem", "-q", *[a.format(coll=coll, out=out)
                                                                      for a in CASES[name][0]]],
                               env=ENV, capture_output=True, text=True, timeout=300)
            assert r.returncode == 0, r.stderr
            cache[name] = (digest(coll), digest(out) if out.exists() else None)
        return cache[name]
    return get


@pytest.mark.parametrize(("name", "sig"), [(name, signal.SIGINT) for name in CASES] +
                         [(name, signal.SIGTERM) for name in ("synth", "propagate-labels")])
def test_signal_mid_work_cleans_up(tmp_path, yard, finished, name, sig):
    coll = tmp_path / "coll"
    shutil.copytree(yard, coll)
    out = tmp_path / "out" / "result"
    out.parent.mkdir()
    before = digest(coll)
    args, where = CASES[name]
    p = start(*[a.format(coll=coll, out=out) for a in args])
    watched = out.parent if where == "parent" else coll
    if not wait_for_temporary(p, watched):
        pytest.fail(f"{name} finished before a temporary output appeared: {p.communicate()[1]}")
    p.send_signal(sig)
    assert_interrupted(p, sig)
    assert leftovers(coll) == [] and leftovers(out.parent) == []
    after_coll, after_out = finished(name)
    got = (digest(coll), digest(out) if out.exists() else None)
    # all old (interrupted in time) or all new (the signal came after the last rename): never a mix
    assert got in ((before, None), (after_coll, after_out)), "an interrupted command left a mix of old and new"


def handlers_installed(pid: int) -> bool:
    """ctem's handlers are in place: the process catches SIGTERM (Python alone does not)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs /proc to see when start-up began")
@pytest.mark.parametrize("after", [0.0, 0.3])
def test_signal_during_start_up(tmp_path, yard, after):
    """From the moment ctem's entry point runs, while Python still imports its command line (torch, Open3D: a
    second or more): not a traceback. (A signal during Python's own start-up, before any of ctem runs, ends the
    way Python ends it.)"""
    out = tmp_path / "out"
    p = start("build-splits", yard, out)
    deadline = time.monotonic() + 60
    while not handlers_installed(p.pid):
        assert p.poll() is None and time.monotonic() < deadline, "ctem never installed its signal handlers"
        time.sleep(0.002)
    time.sleep(after)
    if p.poll() is not None:
        pytest.fail(f"build-splits finished within {after} s")
    p.send_signal(signal.SIGINT)
    if p.wait(timeout=120) == 0:
        # the signal came after the command's last step (it printed its whole table: seen under load, when start-up
        # took less than `after` and Python was already finalising): a finished run, never a partial one
        err = p.communicate()[1]
        assert "Traceback" not in err and "chart" in err, err
        assert (out / "splits.json").is_file() and leftovers(tmp_path) == []
        return
    assert_interrupted(p, signal.SIGINT)
    assert not out.exists() and leftovers(tmp_path) == []


def test_error_after_progress_bars_is_the_only_line(tmp_path, yard):
    """An error met mid-run, with progress bars on and stderr a pipe: one line, no bar's last frame before it."""
    coll = tmp_path / "coll"
    shutil.copytree(yard, coll)
    for bad in sorted((coll / "trials" / "trial_002" / "labels").glob("*.png"))[1:]:  # met after trials 0 and 1
        bad.write_bytes(b"not a png")
    p = start("build-splits", coll, tmp_path / "out", "--label-source", "labels")
    _, err = p.communicate(timeout=300)
    lines = [line for line in err.splitlines() if line.strip()]
    assert p.returncode == 1, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "trial_002" in lines[0], err


def test_ignored_sigint_is_kept(tmp_path, yard):
    """An inherited "ignore SIGINT" (a script's background job, nohup) is kept: the command runs to its end."""
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "ctem", "-q", "build-splits", str(yard), str(out)], env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert (out / "splits.json").is_file()


def test_a_signal_inside_a_weakref_callback_still_interrupts(tmp_path):
    """Python only prints an exception raised in a weakref callback or a finaliser and goes on; a SIGINT that lands
    there (build-splits hit it once in a suite run) must still end the command, without a traceback."""
    script = tmp_path / "s.py"
    script.write_text(
        "import os, signal, sys, time, weakref\n"
        "from ctem import interrupts\n"
        "interrupts.install()\n"
        "class A: pass\n"
        "def cb(_):\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    for _ in range(1000): pass\n"
        "a = A(); r = weakref.ref(a, cb)\n"
        "try:\n"
        "    del a\n"
        "    t = time.time()\n"
        "    while time.time() - t < 2: pass\n"
        "    print('not interrupted')\n"
        "except interrupts.Interrupted as e:\n"
        "    print('interrupted', e.code)\n")
    import subprocess
    import sys as _sys

    r = subprocess.run([_sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "interrupted 130" and "Traceback" not in r.stderr, (r.stdout, r.stderr)


MKDIR_SIGNAL = """
import os, signal, sys
from pathlib import Path
real = Path.mkdir
nth = int(sys.argv[1])
seen = []
def mkdir(self, *a, **k):
    real(self, *a, **k)
    if ".tmp-" in self.name:  # a build folder: the signal lands right after it exists (as close as it can be)
        seen.append(self.name)
        if len(seen) == nth:
            os.kill(os.getpid(), signal.SIGINT)
Path.mkdir = mkdir
sys.argv = ["ctem", *sys.argv[2:]]
from ctem.entry import run
run()
"""


@pytest.mark.parametrize(("args", "nth"), [
    (["make-partial", "{coll}", "--source", "ground_truth"], 1),
    (["make-partial", "{coll}", "--source", "ground_truth"], 2),
    (["propagate-labels", "{coll}", "--overwrite", "--workers", "1"], 2),
])
def test_signal_just_after_a_build_folder_is_made(tmp_path, yard, args, nth):
    """A signal in the instant between a build folder's mkdir and the code that removes it on an error (the
    suite's make-partial case hit it once in CI: a ``.partial.tmp-`` folder left in a trial): nothing left."""
    coll = tmp_path / "coll"
    shutil.copytree(yard, coll)
    before = digest(coll)
    script = tmp_path / "s.py"
    script.write_text(MKDIR_SIGNAL)
    p = subprocess.Popen([sys.executable, str(script), str(nth), *[a.format(coll=coll) for a in args]], env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert_interrupted(p, signal.SIGINT)
    assert leftovers(coll) == [] and digest(coll) == before
