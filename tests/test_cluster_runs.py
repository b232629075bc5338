"""benchmark-models and predict-properties on a Dask cluster (``--cluster ADDRESS``): a
``distributed.LocalCluster`` of two single-threaded worker processes gives the files of a local run.

benchmark-models: every file is byte-identical except the timings, which no two runs share (local or not):
``train_seconds``, ``loader_share``, ``latency_ms`` and ``fps`` in ``benchmark.json`` and the FPS columns of
``table.md``; the per-epoch ``seconds``, ``wall_seconds``, ``images_per_second``, ``data_seconds``,
``compute_seconds`` and ``loader_share`` of the history in ``train.json`` and ``checkpoint.pt``, and the
``loader``'s ``decode_seconds`` in ``train.json``; and ``checkpoint.pt`` itself, a zip whose record names come
from the temporary file's name (torch.save), so it is compared by content: every
tensor of the model, optimiser and scheduler exactly, the rest as data."""

from __future__ import annotations

import io
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from conftest import tree
from seg_fixtures import make_tiny_dataset

from ctem.cli import main
from ctem.seg.benchmark import BenchmarkConfig, benchmark_models

FAST = dict(epochs=1, size=(32, 48), batch_size=4, workers=0, threads=1, profile_size=(32, 48), profile_threads=1,
            fps_warmup=0, fps_repeats=1, fresh_process=False, seed=3)
RUN_TIMINGS = ("train_seconds", "loader_share", "latency_ms", "fps")
EPOCH_TIMINGS = ("seconds", "wall_seconds", "images_per_second", "data_seconds", "compute_seconds", "loader_share")


pytestmark = pytest.mark.usefixtures("no_cluster_env")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("cluster_runs") / "ds", n_train=6, n_val=1, n_test=2,
                             n_partial=2)


def _history(history: list[dict]) -> list[dict]:
    return [{k: v for k, v in h.items() if k not in EPOCH_TIMINGS} for h in history]


def _same_state(a, b, where: str) -> None:
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for k in a:
            _same_state(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_state(x, y, f"{where}/{i}")
    else:
        assert a == b, (where, a, b)


def _without_fps(table: str) -> list[list[str]]:
    rows = [[c.strip() for c in ln.split("|")] for ln in table.splitlines()]
    header = next(r for r in rows if "Method" in r or "Model" in r)
    fps = [i for i, c in enumerate(header) if c.startswith("FPS")]
    assert fps, header
    return [[c for i, c in enumerate(r) if i not in fps or len(r) != len(header)] for r in rows]


def same_benchmark(local: Path, other: Path) -> None:
    """The benchmark folders hold the same files, equal but for the timings (see the module docstring)."""
    a, b = tree(local), tree(other)
    assert sorted(a) == sorted(b)
    for name in a:
        if name == "benchmark.json":
            ja, jb = json.loads(a[name]), json.loads(b[name])
            for j in (ja, jb):
                for row in j["runs"]:
                    assert row["fps"]["cpu"] > 0 and row["train_seconds"] > 0
                    for k in RUN_TIMINGS:
                        row.pop(k)
            assert ja == jb
        elif name == "table.md":
            assert _without_fps(a[name].decode()) == _without_fps(b[name].decode())
        elif name.endswith("train.json"):
            ja, jb = json.loads(a[name]), json.loads(b[name])
            ja["history"], jb["history"] = _history(ja["history"]), _history(jb["history"])
            for j in (ja, jb):  # how long the decoding of the train split took
                j.get("loader", {}).pop("decode_seconds", None)
            assert ja == jb, name
        elif name.endswith("checkpoint.pt"):
            ca, cb = (torch.load(io.BytesIO(x[name]), weights_only=False) for x in (a, b))
            ca["history"], cb["history"] = _history(ca["history"]), _history(cb["history"])
            _same_state(ca, cb, name)
        else:
            assert a[name] == b[name], f"{name} differs"


@pytest.mark.parametrize("study", ["none", "partial-ratio"])
def test_benchmark_runs_on_the_cluster_give_the_files_of_a_local_run(study, client, dataset, tmp_path):
    """One task per run (a model; a fully labelled share), on either worker; the files equal the local run's."""
    import distributed

    extra = (dict(models=("dabnet-lite", "contextnet")) if study == "none"
             else dict(models=("dabnet-lite",), ratios=(0, 100), ratio_images=4))
    config = BenchmarkConfig(study=study, **FAST, **extra)
    local = benchmark_models(dataset, tmp_path / "local", config=config)
    with distributed.get_task_stream(client=client) as stream:
        on_cluster = benchmark_models(dataset, tmp_path / "cluster",
                                      config=replace(config, cluster=client.scheduler.address))
    keys = [str(t["key"]) for t in stream.data if str(t["key"]).startswith("ctem-benchmark runs-")]
    assert len(keys) == 2, keys
    assert on_cluster.files == local.files and on_cluster.profile == local.profile
    same_benchmark(tmp_path / "local", tmp_path / "cluster")
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
    if study == "partial-ratio":  # one network, profiled once: both runs share its latency, as locally
        assert on_cluster.runs[0]["latency_ms"] == on_cluster.runs[1]["latency_ms"]


def test_benchmark_cli_passes_the_cluster(dataset, tmp_path, monkeypatch):
    """--cluster and CTEM_CLUSTER reach the library (the runs themselves are tested above)."""
    import ctem.seg.benchmark as benchmark

    seen = []
    monkeypatch.setattr(benchmark, "benchmark_models", lambda *a, config, **k: seen.append(config) or None)
    monkeypatch.setattr("ctem.cli.seg.show_benchmark", lambda report: None)
    assert main(["-q", "benchmark-models", str(dataset), str(tmp_path / "o"), "--cluster", "tcp://h:8786"]) == 0
    assert seen[-1].cluster == "tcp://h:8786"
    assert main(["-q", "benchmark-models", str(dataset), str(tmp_path / "o")]) == 0
    assert seen[-1].cluster is None


# --- predict-properties -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def property_world(tmp_path_factory) -> dict[str, Path]:
    """A one-trial collection (56 frames), its properties.json and an untrained checkpoint."""
    from properties_fakes import make_checkpoint, make_collection

    from ctem.io.classes import default_ctem
    from ctem.properties.fit_collection import fit_properties

    root = tmp_path_factory.mktemp("cluster_props")
    make_collection(root / "coll", duration=12.0, seed=3)
    fit_properties(root / "coll", root / "fit")
    return {"coll": root / "coll", "properties": root / "fit" / "properties.json",
            "ckpt": make_checkpoint(root / "ckpt.pt", default_ctem())}


@pytest.mark.parametrize("source", ["collection", "dataset"])
def test_predict_properties_chunks_on_the_cluster_give_the_bytes_of_a_local_run(
        source, client, property_world, dataset, tmp_path, monkeypatch):
    """Chunks of 3 images, one task each, on either worker: maps.h5 and the pictures are byte-identical (the
    workers run torch on the caller's thread count: the maps' last bits depend on it)."""
    import distributed

    import ctem.properties.predict as predict

    monkeypatch.setattr(predict, "CLUSTER_CHUNK_IMAGES", 3)
    src = property_world["coll"] if source == "collection" else dataset
    args = [str(src), "--model", str(property_world["ckpt"]), "--properties", str(property_world["properties"]),
            "--pictures", "4", *(["--every", "5"] if source == "collection" else [])]
    assert main(["-q", "predict-properties", *args, str(tmp_path / "local")]) == 0
    with distributed.get_task_stream(client=client) as stream:
        assert main(["-q", "predict-properties", *args, str(tmp_path / "cluster"), "--cluster",
                     client.scheduler.address]) == 0
    local, other = tree(tmp_path / "local"), tree(tmp_path / "cluster")
    assert len([k for k in local if k.startswith("pictures/")]) == 4
    assert sorted(other) == sorted(local)
    assert [k for k in local if local[k] != other[k]] == []
    n_images = 12 if source == "collection" else 9
    keys = [str(t["key"]) for t in stream.data if str(t["key"]).startswith("ctem-property maps-")]
    assert len(keys) == -(-n_images // 3), keys
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_a_failed_chunk_is_one_line_and_leaves_nothing(client, property_world, tmp_path, monkeypatch, capsys):
    import shutil

    import ctem.properties.predict as predict

    monkeypatch.setattr(predict, "CLUSTER_CHUNK_IMAGES", 2)
    ds = tmp_path / "ds"
    make_tiny_dataset(ds, n_train=2, n_val=0, n_test=3)
    shutil.rmtree(ds / "img_dir" / "train")
    bad = sorted((ds / "img_dir" / "test").glob("*.png"))[2]
    bad.write_bytes(b"not a png")
    out = tmp_path / "maps"
    assert main(["-q", "predict-properties", str(ds), str(out), "--model", str(property_world["ckpt"]),
                 "--properties", str(property_world["properties"]), "--cluster", client.scheduler.address]) == 1
    err = " ".join(capsys.readouterr().err.split())
    assert err.count("error:") == 1 and f"images test/{bad.stem} to test/{bad.stem}" in err, err
    assert not out.exists() and not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
