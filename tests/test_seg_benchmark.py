"""benchmark-models: Table V comparison, the blocks grid (Table IV), the partial-ratio study (Fig. 11)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from seg_fixtures import make_tiny_dataset

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.schema import read_json
from ctem.seg.benchmark import (
    BenchmarkConfig,
    benchmark_models,
    partial_ratio_selection,
    run_demo_benchmark,
    selection_items,
)
from ctem.seg.data import open_dataset
from ctem.seg.models import build
from ctem.seg.profile import complexity_gmac
from ctem.stage import ParamError

FAST = dict(epochs=1, batch_size=4, workers=0, threads=1, profile_size=(32, 48), profile_threads=1,
            fps_warmup=1, fps_repeats=2, fresh_process=False)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("bench") / "ds", n_train=10, n_val=1, n_test=2, n_partial=3)


def test_partial_ratio_selection_uses_the_stated_shares(dataset):
    ds = open_dataset(dataset)
    ratios = (0, 10, 20, 40, 60, 80, 100)
    sel = partial_ratio_selection(ds.samples, 10, ratios, seed=3)
    counts = {r: sum(kind == "full" for _, kind in v) for r, v in sel.items()}
    assert counts == {0: 0, 10: 1, 20: 2, 40: 4, 60: 6, 80: 8, 100: 10}
    stems = [[s.stem for s, _ in v] for v in sel.values()]
    assert all(st == stems[0] for st in stems) and len(stems[0]) == 10
    fulls = [{s.stem for s, kind in v if kind == "full"} for v in sel.values()]
    assert all(a <= b for a, b in zip(fulls, fulls[1:], strict=False))  # nested shares
    items = selection_items(sel[40])
    for (s, kind), (img, lab) in zip(sel[40], items, strict=True):
        assert img == s.image and lab == (s.full_annotation if kind == "full" else s.partial_annotation)
        assert "ann_full_dir" in str(lab) if kind == "full" else "ann_partial_dir" in str(lab)
    # a fixed number of images: fewer available -> all of them; more -> a seeded subset
    assert len(partial_ratio_selection(ds.samples, 500, (50,), 0)[50]) == 10
    sub = partial_ratio_selection(ds.samples, 4, (50,), 0)[50]
    assert len(sub) == 4 and sum(kind == "full" for _, kind in sub) == 2
    assert [s.stem for s, _ in sub] == [s.stem for s, _ in partial_ratio_selection(ds.samples, 4, (50,), 0)[50]]


def test_partial_ratio_needs_samples_with_both_labels(dataset):
    ds = open_dataset(dataset)
    no_partial = [s for s in ds.samples if s.split != "train"]
    with pytest.raises(CtemError, match="full_annotation and partial_annotation"):
        partial_ratio_selection(no_partial, 500, (0, 100))


def test_cli_benchmark_models_writes_json_table_and_pictures(dataset, tmp_path):
    out = tmp_path / "bench"
    rc = main(["--quiet", "benchmark-models", str(dataset), "--models", "dabnet-lite", "--epochs", "1",
               "--size", "32x48", "--batch-size", "4", "--workers", "0", "--threads", "1", "--profile-size", "36x60",
               "--fps-repeats", "2", str(out)])
    assert rc == 0
    result = read_json(out / "benchmark.json", "benchmark")
    (row,) = result["runs"]
    assert row["model"] == "dabnet-lite" and row["params"] == 394_748
    assert row["train_images"] == 10 and result["profile"]["size"] == [36, 60]
    assert row["gmac"] == pytest.approx(complexity_gmac(build("dabnet-lite", 6), 36, 60))  # from a fresh process
    assert row["fps"]["cpu"] == pytest.approx(1e3 / row["latency_ms"]["cpu"])
    assert sum(map(sum, row["confusion"])) == 2 * 32 * 48  # every test pixel labelled
    assert 0.0 <= row["miou"] <= 1.0 and len(row["iou"]) == 6
    text = (out / "table.md").read_text()
    header = next(ln for ln in text.splitlines() if ln.startswith("| Method"))
    for col in ("mIoU (%)", "Params (M)", "FLOPs (G)", "torch GFLOPs", "FPS (cpu)", "IoU soil", "IoU background"):
        assert col in header
    assert "| dabnet-lite | " in text and "| 0.39 |" in text
    for pic in ("confusion_dabnet-lite.png", "predictions_dabnet-lite.png"):
        assert (out / pic).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "runs" / "dabnet-lite" / "checkpoint.pt").is_file()
    # no overwrite without --overwrite
    assert main(["--quiet", "benchmark-models", str(dataset), "--models", "dabnet-lite", str(out)]) == 1


def test_blocks_study_runs_the_table_iv_grid(dataset, tmp_path):
    result = benchmark_models(dataset, tmp_path / "blocks", config=BenchmarkConfig(study="blocks", **FAST))
    grid = [(r["modules"][0], r["modules"][1], r["batch_size"]) for r in result.runs]
    assert grid == [(3, 6, 4), (2, 4, 4), (2, 2, 4), (2, 2, 8)]
    assert [r["params"] for r in result.runs] == [753_276, 563_196, 394_748, 394_748]
    text = (tmp_path / "blocks" / "table.md").read_text()
    assert "| M | N | Batch-size | mIoU (%) |" in text
    assert read_json(tmp_path / "blocks" / "benchmark.json", "benchmark") == result.to_json()  # the report is the file


def test_partial_ratio_study_writes_the_curve(dataset, tmp_path):
    cfg = BenchmarkConfig(study="partial-ratio", ratios=(0, 50, 100), ratio_images=6, **FAST)
    result = benchmark_models(dataset, tmp_path / "ratio", config=cfg)
    assert [(r["full_ratio"], r["n_full"], r["n_partial"]) for r in result.runs] == [
        (0.0, 0, 6), (50.0, 3, 3), (100.0, 6, 0)]
    assert all(r["train_images"] == 6 for r in result.runs)
    assert (tmp_path / "ratio" / "partial_ratio.png").is_file()
    assert "| Model | Full (%) | Full imgs | Partial imgs |" in (tmp_path / "ratio" / "table.md").read_text()


def test_demo_benchmark_marks_the_toy_budget(dataset, tmp_path):
    result = run_demo_benchmark(dataset, tmp_path / "demo", models=("dabnet-lite",), epochs=1, size=(32, 48),
                                profile_size=(32, 48), fresh_process=False)
    text = (tmp_path / "demo" / "table.md").read_text()
    assert "Toy budget" in text and "not comparable" in text
    assert result.budget["note"].startswith("Toy budget")
    assert {"confusion_dabnet-lite.png", "predictions_dabnet-lite.png"} <= set(result.files["pictures"])


def test_bad_input_gives_clear_messages(dataset, tmp_path, capsys):
    assert main(["benchmark-models", str(dataset), "--models", "dabnet,nonet", str(tmp_path / "o")]) == 1
    assert "unknown model(s) nonet" in capsys.readouterr().err
    assert main(["benchmark-models", str(dataset), "--study", "everything", str(tmp_path / "o")]) == 1
    assert main(["benchmark-models", str(dataset), "--size", "big", str(tmp_path / "o")]) == 1
    assert "--size must be HxW" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(["benchmark-models", str(dataset), "--device", "cuda", str(tmp_path / "o")]) == 1
        assert "CUDA is not available" in capsys.readouterr().err
    broken = make_tiny_dataset(tmp_path / "broken", n_train=2, n_val=0, n_test=1)
    (broken / "stats.json").unlink()
    with pytest.raises(CtemError, match="fails validation.*stats.json"):
        benchmark_models(broken, tmp_path / "o2", config=BenchmarkConfig(models=("dabnet-lite",), **FAST))
    assert not (tmp_path / "o").exists() and not (tmp_path / "o2").exists()


def test_every_registered_model_takes_an_odd_size():
    # benchmark-models trains every listed model at the --size given: none may need a special size
    from ctem.seg.models import names

    x = torch.randn(1, 3, 33, 47)
    for name in names():
        with torch.no_grad():
            out = build(name, 6).eval()(x)
        assert out.shape == (1, 6, 33, 47), name


def test_numeric_options_are_checked_finite_and_in_range_by_name(dataset, tmp_path, capsys):
    """A bad number is one clean error naming its parameter (the option on the command line), before any work."""
    out = tmp_path / "bad"
    for args, message in (
        (["--seed", "-1"], "--seed must be >= 0, got -1"),
        (["--ratios", "nan,50"], "--ratios must be a finite number, got nan"),
        (["--ratios", "0,120"], "--ratios must be <= 100, got 120"),
        (["--ratio-images", "0"], "--ratio-images must be >= 1, got 0"),
        (["--epochs", "0"], "--epochs must be >= 1, got 0"),
        (["--fps-repeats", "0"], "--fps-repeats must be >= 1, got 0"),
        (["--profile-size", "36"], "--profile-size must be HxW (e.g. 540x960), got '36'"),
        (["--study", "everything"], "--study must be one of none, blocks, partial-ratio"),
    ):
        capsys.readouterr()
        assert main(["benchmark-models", str(dataset), str(out), *args]) == 1, args
        err = " ".join(capsys.readouterr().err.split())
        assert f"error: {message}" in err and err.count("error:") == 1, (args, err)
    assert not out.exists()
    with pytest.raises(ParamError, match=r"^profile_threads must be >= 1, got 0$"):
        BenchmarkConfig(profile_threads=0)
    with pytest.raises(ParamError, match=r"^ratio_images must be >= 1, got 0$"):
        partial_ratio_selection(open_dataset(dataset).samples, 0, (50,))


def test_benchmark_plans_are_the_shared_plan_without_a_budget():
    """benchmark-models runs the studies' plan of one table, with no headline run and no time limit; its run names
    (the folders under runs/) are those of before."""
    from ctem.seg.benchmark import benchmark_plan
    from ctem.seg.benchmark_plan import plan_runs

    none = benchmark_plan(BenchmarkConfig(), ("contextnet", "dabnet-lite"))
    assert [(p.name, p.model, p.batch_size, p.tables) for p in none] == [
        ("contextnet", "contextnet", 8, ("table5",)), ("dabnet-lite", "dabnet-lite", 8, ("table5",))]
    blocks = benchmark_plan(BenchmarkConfig(study="blocks"), ("dabnet",))
    assert [p.name for p in blocks] == ["dabnet-m3n6-b4", "dabnet-m2n4-b4", "dabnet-m2n2-b4", "dabnet-m2n2-b8"]
    assert [(p.modules, p.batch_size) for p in blocks] == [((3, 6), 4), ((2, 4), 4), ((2, 2), 4), ((2, 2), 8)]
    ratio = benchmark_plan(BenchmarkConfig(study="partial-ratio", ratios=(0, 50)), ("dabnet-lite", "enet"))
    assert [(p.name, p.ratio) for p in ratio] == [("dabnet-lite-full0", 0.0), ("dabnet-lite-full50", 50.0),
                                                  ("enet-full0", 0.0), ("enet-full50", 50.0)]
    assert all(p.time_limit_s is None and not p.headline for p in none + blocks + ratio)
    # with a headline, seeds and a budget the same plan is the studies': a long headline run, then equal runs, the
    # headline model's first one being Table IV's (2, 2) batch-8 row
    studies = plan_runs(("table5", "table4"), batch_size=8, models=("contextnet", "dabnet-lite"),
                        headline="dabnet-lite", budget_s=600.0, headline_share=0.5, seeds=(0, 1),
                        repeated=("contextnet",))
    assert [p.name for p in studies] == ["dabnet-lite-long", "dabnet-lite", "dabnet-lite-s1", "contextnet",
                                         "contextnet-s1", "dabnet-m3n6-b4", "dabnet-m2n4-b4", "dabnet-m2n2-b4"]
    assert studies[0].headline and studies[0].time_limit_s == 300.0
    assert studies[1].tables == ("table5", "table4") and studies[2].tables == ("table5",)
    assert [p.time_limit_s for p in studies[1:]] == [42.857] * 7


def test_run_settings_have_one_default_each():
    """TrainConfig, RunSettings, BenchmarkConfig and the studies' parameters share their run settings' defaults;
    ctem train, benchmark-models and ctem studies show the same epoch default (the command line's 100)."""
    import typer

    from ctem.cli import app
    from ctem.seg.config import PROFILE_SIZE, RunSettings, TrainConfig
    from ctem.seg.studies import StudiesParams

    for f in ("size", "device", "batch_size", "seed", "workers", "threads", "augment"):
        studies = StudiesParams.default("seeds")[0] if f == "seed" else StudiesParams.default(f)  # the first seed
        assert RunSettings.default(f) == TrainConfig.default(f) == BenchmarkConfig.default(f) == studies, f
    for f in ("ratio_images", "ratios", "profile_size", "profile_threads", "fps_warmup", "fps_repeats", "overlays",
              "fresh_process"):
        assert RunSettings.default(f) == BenchmarkConfig.default(f) == StudiesParams.default(f), f
    assert RunSettings.default("class_weight_c") == TrainConfig.default("class_weight_c") == \
        StudiesParams.default("class_weight_c") == 1.1  # the paper's c (eq. 3)
    assert BenchmarkConfig.default("profile_size") == PROFILE_SIZE == (540, 960)
    assert TrainConfig().epochs == BenchmarkConfig().epochs == StudiesParams().max_epochs == 100
    commands = typer.main.get_command(app).commands
    defaults = {name: {p.name: p.default for p in commands[name].params} for name in ("train", "benchmark-models",
                                                                                      "studies", "models")}
    assert defaults["train"]["epochs"] == defaults["benchmark-models"]["epochs"] == 100
    assert defaults["studies"]["max_epochs"] == 100
    assert defaults["benchmark-models"]["profile_size"] == defaults["studies"]["profile_size"] == "540x960"
    assert defaults["models"]["size"] == "540x960"
