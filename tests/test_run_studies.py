"""``ctem studies`` (ctem.seg.studies, ctem.cli.studies): the paper's studies at a budget, resumable run by run, and
the results document rendered from the kept JSON alone.

The dataset is the session's small yard (3 trials at 90x160) with partial masks cut from its ground truth, split by
trial; the budget is tiny (a fraction of a second per run, so every run trains its one guaranteed epoch) with two
Table V models and two Fig. 11 shares: seven runs.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ctem.cli import main as ctem_main
from ctem.errors import CtemError
from ctem.io.labels import read_label
from ctem.io.schema import read_json
from ctem.seg.colour_baseline import GaussianColourClassifier
from ctem.seg.data import open_dataset
from ctem.seg.studies import (
    HEADLINE,
    StudiesParams,
    git_commit,
    plan_runs,
    run_studies,
    saturating_fit,
)

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(budget_minutes=0.001, headline_share=0.0, seeds=(0,), max_epochs=3, size=(45, 80),
            models=("dabnet-lite", "contextnet"), ratios=(0, 100),
            workers=0, threads=1, profile_size=(36, 64), profile_threads=1, fps_warmup=0, fps_repeats=1, overlays=2,
            fresh_process=False)
RUNS = ["dabnet-lite", "dabnet-lite-full0", "dabnet-lite-full100", "contextnet", "dabnet-m3n6-b4", "dabnet-m2n4-b4",
        "dabnet-m2n2-b4"]  # plan order: the goals' runs first


#: TINY as the command's options (in the command's order, which the recorded command line keeps)
TINY_ARGS = ["--budget-minutes", "0.001", "--headline-share", "0", "--max-epochs", "3", "--size", "45x80",
             "--models", "dabnet-lite,contextnet", "--ratios", "0,100", "--seeds", "0", "--profile-size", "36x64",
             "--profile-threads", "1", "--fps-warmup", "0",
             "--fps-repeats", "1", "--overlays", "2", "--workers", "0", "--threads", "1", "--in-process-profile"]


def _page(results: Path, doc: Path) -> str:
    """``ctem studies --report-only``: the document from the kept JSON alone."""
    assert ctem_main(["-q", "studies", "--report-only", "--results", str(results), "--doc", str(doc)]) == 0
    return doc.read_text()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, small_yard) -> Path:
    base = tmp_path_factory.mktemp("studies")
    coll = base / "coll"
    shutil.copytree(small_yard, coll)
    assert ctem_main(["-q", "make-partial", str(coll), "--source", "ground_truth"]) == 0
    assert ctem_main(["-q", "build-splits", str(coll), str(base / "ds"), "--label-source", "ground_truth",
                      "--ratios", "0.34,0.33,0.33"]) == 0
    return base / "ds"


def test_plan_gives_every_compared_run_the_same_budget():
    """The default plan on the CPU: one long DABNet-Lite run (the headline, a third of the 180 minutes), then 38 runs
    at one equal limit: DABNet-Lite, DABNet (the best peer) and every Fig. 11 share at seeds 0, 1 and 2, the other
    eight peers and Table IV's three other settings once."""
    plans = plan_runs(StudiesParams())
    names = [p.name for p in plans]
    assert len(set(names)) == len(names) == 1 + 3 + 7 * 3 + 3 + 8 + 3
    long, equal = plans[0], plans[1:]
    assert (long.name, long.model, long.headline, long.tables) == ("dabnet-lite-long", HEADLINE, True, ("table5",))
    assert long.time_limit_s == pytest.approx(60 * 60)
    assert {p.time_limit_s for p in equal} == {math.floor(120 * 60 / 38 * 1000) / 1000}
    assert 180 * 60 - 0.05 < sum(p.time_limit_s for p in plans) <= 180 * 60
    assert not any(p.headline for p in equal)
    # the rows: DABNet-Lite's equal runs (the first also Table IV's (2, 2) batch-8 row), then Fig. 11's by share
    assert [(p.name, p.seed, p.row, p.tables) for p in plans[1:4]] == [
        ("dabnet-lite", 0, "dabnet-lite", ("table5", "table4")), ("dabnet-lite-s1", 1, "dabnet-lite", ("table5",)),
        ("dabnet-lite-s2", 2, "dabnet-lite", ("table5",))]
    assert [p.name for p in plans[4:7]] == ["dabnet-lite-full0", "dabnet-lite-full0-s1", "dabnet-lite-full0-s2"]
    rows = {}
    for p in plans:
        rows.setdefault(p.row, []).append(p.seed)
    assert rows["dabnet"] == [0, 1, 2] and rows["enet"] == [0] and rows["dabnet-m3n6-b4"] == [0]
    assert all(rows[f"dabnet-lite-full{r}"] == [0, 1, 2] for r in (0, 10, 20, 40, 60, 80, 100))
    assert sorted(p.model for p in plans if "table5" in p.tables and p.seed == 0 and not p.headline) == sorted(
        ["esnet", "espnetv2", "fast-scnn", "lednet", "contextnet", "edanet", "cgnet", "enet", "dabnet", HEADLINE])
    assert [(p.modules, p.batch_size) for p in plans if "table4" in p.tables] == [
        ((2, 2), 8), ((3, 6), 4), ((2, 4), 4), ((2, 2), 4)]
    # one seed and no long run: every run the same share; on CUDA the paper's budget: epochs, no time limit
    one = plan_runs(StudiesParams(seeds=(4,), headline_share=0))
    assert len(one) == 20 and {p.time_limit_s for p in one} == {180 * 60 / 20}
    assert one[0].name == HEADLINE and one[0].headline and {p.seed for p in one} == {4}
    cuda = plan_runs(StudiesParams(device="cuda"))
    assert all(p.time_limit_s is None for p in cuda) and cuda[0].name == HEADLINE and cuda[0].headline
    assert plan_runs(StudiesParams(device="cuda", budget_minutes=30))[0].time_limit_s == pytest.approx(600)
    assert StudiesParams().training_size((540, 960)) == (135, 240)
    assert StudiesParams(device="cuda").training_size((540, 960)) == (540, 960)


def test_saturating_fit_recovers_a_known_curve():
    a, b, tau = 0.9, 0.6, 3.0
    hist = [{"epoch": e, "val_miou": a - b * np.exp(-(e - 1) / tau)} for e in range(1, 13)]
    fit = saturating_fit(hist)
    assert fit is not None and fit.determined
    assert fit.a == pytest.approx(a, abs=1e-4) and fit.tau == pytest.approx(tau, rel=1e-3)
    e85 = fit.epochs_to(0.85)
    assert e85 == pytest.approx(1 - tau * np.log(0.05 / b), rel=1e-3)
    assert fit.epochs_to(0.95) is None  # above the asymptote
    # a straight rise has not begun to saturate: no asymptote is claimed
    line = [{"epoch": e, "val_miou": 0.05 * e} for e in range(1, 7)]
    fit = saturating_fit(line)
    assert fit is None or not fit.determined
    assert saturating_fit(hist[:3]) is None


def test_colour_classifier_table_is_the_per_pixel_decision():
    rng = np.random.default_rng(0)
    # two classes of clearly different colours, a third of mixed noise
    label = rng.integers(0, 3, (40, 60)).astype(np.uint8)
    centres = np.array([[200, 60, 40], [40, 90, 210], [120, 120, 120]], np.float64)
    image = np.clip(centres[label] + rng.normal(0, 25, (40, 60, 3)), 0, 255).astype(np.uint8)
    label[:2] = 255  # ignored rows take no part in the fit
    clf = GaussianColourClassifier(4).fit([(image, label)])
    assert clf.log_prior[3] == -np.inf  # a class without pixels is never predicted
    probe = rng.integers(0, 256, (50, 70, 3)).astype(np.uint8)
    direct = clf.predict(probe)  # no table yet: pixel by pixel
    clf.lut()
    assert np.array_equal(clf.predict(probe), direct) and np.array_equal(clf.predict(image), clf.predict_direct(image))
    keep = label != 255
    assert (clf.predict(image)[keep] == label[keep]).mean() > 0.9
    assert set(np.unique(clf.lut())) <= {0, 1, 2}


def test_git_commit_reads_head_refs_and_packed_refs(tmp_path):
    sha1, sha2 = "a" * 40, "0123456789abcdef0123456789abcdef01234567"
    repo = tmp_path / "repo"
    (repo / ".git" / "refs" / "heads").mkdir(parents=True)
    (repo / "sub" / "deeper").mkdir(parents=True)
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (repo / ".git" / "refs" / "heads" / "main").write_text(sha1 + "\n")
    assert git_commit(repo / "sub" / "deeper") == sha1
    (repo / ".git" / "refs" / "heads" / "main").unlink()
    (repo / ".git" / "packed-refs").write_text(f"# pack-refs with: peeled\n{sha2} refs/heads/main\n")
    assert git_commit(repo) == sha2
    (repo / ".git" / "HEAD").write_text(sha1 + "\n")  # detached
    assert git_commit(repo) == sha1
    assert git_commit(tmp_path / "elsewhere") is None or (tmp_path / ".git").exists()


def test_studies_tables_resume_and_report_only(dataset, tmp_path):
    results, work, doc = tmp_path / "results", tmp_path / "work", tmp_path / "results.md"
    params = StudiesParams(**TINY)

    # an invocation interrupted after its third run keeps those three
    class Interrupted(Exception):
        pass

    finished: list[str] = []

    def stop_after_three(record, ran):
        finished.append(record["name"])
        if len(finished) == 3:
            raise Interrupted

    with pytest.raises(Interrupted):
        run_studies(dataset, results, params=params, work=work, command="run 1", on_run=stop_after_three)
    kept = sorted(p.stem for p in (results / "runs").iterdir())
    assert kept == sorted(RUNS[:3])
    mtimes = {n: (results / "runs" / f"{n}.json").stat().st_mtime_ns for n in RUNS[:3]}

    # the next invocation, by the command with the same parameters, skips them and runs the rest
    args = ["studies", str(dataset), "--results", str(results), "--doc", str(doc), "--work", str(work), *TINY_ARGS]
    assert ctem_main(["-q", *args]) == 0
    report = read_json(results / "studies.json", "studies")
    assert report["skipped"] == RUNS[:3] and report["ran"] == RUNS[3:]
    assert report["command"] == "ctem " + " ".join(args)
    assert {n: (results / "runs" / f"{n}.json").stat().st_mtime_ns for n in RUNS[:3]} == mtimes
    recs = {n: read_json(results / "runs" / f"{n}.json", "studies_run") for n in RUNS}
    # tiny budget: every run trained its one guaranteed epoch and stopped by time
    assert all(r["epochs"] == 1 and r["stopped_by"] == "time" and len(r["history"]) == 1 for r in recs.values())

    # scores are those of the confusion matrix; every test pixel is counted, by the network and the colour classifier
    ds = open_dataset(dataset)
    labelled = sum(int((read_label(s.annotation, classes=ds.classes) != 255).sum()) for s in ds.split("test"))
    for r in recs.values():
        cm = np.asarray(r["confusion"], np.float64)
        assert cm.sum() == labelled and np.asarray(r["colour"]["confusion"]).sum() == labelled
        tp = np.diag(cm)
        union = cm.sum(0) + cm.sum(1) - tp
        iou = [tp[k] / union[k] if union[k] else None for k in range(len(tp))]
        assert r["iou"] == pytest.approx(iou)
        assert r["miou"] == pytest.approx(np.mean([v for v in iou if v is not None]))
    assert recs["dabnet-lite-full0"]["n_full"] == 0 and recs["dabnet-lite-full100"]["n_partial"] == 0
    assert recs["dabnet-lite"]["params"] == 394_748 and recs["dabnet-m3n6-b4"]["params"] == 753_276

    text = doc.read_text()
    for heading in ("## Goals", "## Table V", "## Table IV", "## Fig. 11", "## Runs and their budget"):
        assert heading in text
    assert f"`ctem {' '.join(args)}`" in text
    commit = git_commit(ROOT)
    assert f"commit `{commit or 'unknown'}`" in text and report["commit"] == commit
    head = recs["dabnet-lite"]
    assert f"test mIoU **{100 * head['miou']:.1f} %**" in text
    t4 = next(ln for ln in text.splitlines() if ln.startswith("| 2 | 2 | 8 |"))
    assert t4.split(" | ")[3] == f"{100 * head['miou']:.1f}" and t4.split(" | ")[4] == "93.0"  # ours, paper's
    t5 = next(ln for ln in text.splitlines() if ln.startswith("| ContextNet |"))
    assert t5.split(" | ")[1:3] == [f"{100 * recs['contextnet']['miou']:.1f}", "90.7"]
    for name in RUNS:
        assert f"| {name} |" in text
    for ref in ("results/learning_curve.png", "results/ratio_curve.png", "results/confusion_dabnet-lite.png",
                "results/predictions_dabnet-lite.png"):
        assert f"]({ref})" in text
        assert (tmp_path / ref).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the document again from the kept JSON alone: identical text, nothing run (the records stay as they were)
    doc.unlink()
    records = {p.name: p.read_bytes() for p in (results / "runs").iterdir()}
    assert _page(results, doc) == text
    assert {p.name: p.read_bytes() for p in (results / "runs").iterdir()} == records

    # another plan is refused without --overwrite
    with pytest.raises(CtemError, match="recorded under another plan.*--overwrite"):
        run_studies(dataset, results, params=StudiesParams(**{**TINY, "max_epochs": 2}), work=work)


def test_seeds_make_rows_with_a_mean_and_a_spread(dataset, tmp_path):
    """Two seeds, a long headline run and ContextNet as the peer: each repeated row is the mean of its seeds with the
    lowest and highest run, the goals compare the means, and the seeds really differ (their weights do)."""
    results, work, doc = tmp_path / "results", tmp_path / "work", tmp_path / "results.md"
    params = StudiesParams(**{**TINY, "headline_share": 0.5, "seeds": (0, 1), "peer": "contextnet",
                              "studies": ("table5", "fig11")})
    report = run_studies(dataset, results, params=params, work=work)
    assert report.ran == ["dabnet-lite-long", "dabnet-lite", "dabnet-lite-s1", "dabnet-lite-full0",
                          "dabnet-lite-full0-s1", "dabnet-lite-full100", "dabnet-lite-full100-s1", "contextnet",
                          "contextnet-s1"]
    recs = {n: read_json(results / "runs" / f"{n}.json", "studies_run") for n in report.ran}
    assert [recs[n]["seed"] for n in ("dabnet-lite", "dabnet-lite-s1")] == [0, 1]
    assert recs["dabnet-lite-long"]["headline"] and not recs["dabnet-lite"]["headline"]
    assert recs["dabnet-lite"]["time_limit_s"] == recs["contextnet-s1"]["time_limit_s"] < \
        recs["dabnet-lite-long"]["time_limit_s"]
    assert recs["dabnet-lite"]["history"][0]["loss"] != recs["dabnet-lite-s1"]["history"][0]["loss"]
    from ctem.cli.studies_page import write_page
    from ctem.seg.studies import draw_pictures, load_results

    text = write_page(results, doc, load_results(results), draw_pictures(results))
    m = [100 * recs[n]["miou"] for n in ("dabnet-lite", "dabnet-lite-s1")]
    row = next(ln for ln in text.splitlines() if ln.startswith("| DABNet-Lite |"))
    assert row.split(" | ")[1] == f"{sum(m) / 2:.1f} ({min(m):.1f}-{max(m):.1f}, 2 seeds)"
    assert any(ln.startswith("| DABNet-Lite (long budget: the headline run) |") for ln in text.splitlines())
    f0 = [100 * recs[n]["miou"] for n in ("dabnet-lite-full0", "dabnet-lite-full0-s1")]
    row = next(ln for ln in text.splitlines() if ln.startswith("| 0 |"))
    assert row.split(" | ")[3] == f"{sum(f0) / 2:.1f} ({min(f0):.1f}-{max(f0):.1f}, 2 seeds)"
    assert "Table V at an equal budget: DABNet-Lite vs contextnet (means)" in text
    assert "## Headline run: DABNet-Lite at the long budget (dabnet-lite-long" in text
    assert "unequal budgets" not in text  # the long run has its own row; every other row had one limit
    for ref in ("results/table5_bars.png", "results/ratio_curve.png", "results/confusion_dabnet-lite-long.png"):
        assert (tmp_path / ref).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({ref})" in text
    # kept inside another results folder, the same study is a section whose rows are the seeds' means too
    from ctem.cli.studies_page import terrain_section

    section = terrain_section(results, doc).splitlines()
    assert section[0] == "## The synthetic yard, every run at one budget, 2 seed(s) (ds): `results`"
    row = next(ln for ln in section if ln.startswith("| DABNet-Lite |"))
    assert row.split(" | ")[1] == f"{sum(m) / 2:.1f} ({min(m):.1f}-{max(m):.1f}, 2 seeds)"
    assert sum(ln.startswith("| DABNet-Lite |") for ln in section) == 1


def test_a_half_trained_run_resumes_from_its_checkpoint(dataset, tmp_path):
    """A run stored after one epoch, asked for two under --overwrite, trains only the second: its first epoch is the
    checkpoint's. (Only the headline run: Table V of one model, no Table IV or Fig. 11.)"""
    results, work, doc = tmp_path / "results", tmp_path / "work", tmp_path / "results.md"
    one = {**TINY, "models": ("dabnet-lite",), "studies": ("table5",), "budget_minutes": 1000.0, "max_epochs": 1}
    first = run_studies(dataset, results, params=StudiesParams(**one), work=work)
    assert first.ran == [HEADLINE]
    rec1 = read_json(results / "runs" / f"{HEADLINE}.json", "studies_run")
    assert (rec1["epochs"], rec1["stopped_by"], rec1["time_limit_s"]) == (1, "max_epochs", 60_000)
    second = run_studies(dataset, results, params=StudiesParams(**{**one, "max_epochs": 2}), work=work,
                         overwrite=True)
    assert second.ran == [HEADLINE]
    rec2 = read_json(results / "runs" / f"{HEADLINE}.json", "studies_run")
    assert (rec2["resumed_from_epoch"], rec2["epochs"], rec2["stopped_by"]) == (1, 2, "max_epochs")
    assert rec2["history"][0] == rec1["history"][0]  # the kept epoch, not a new one
    assert rec2["train_seconds"] > rec1["train_seconds"]  # the first epoch's time counts in the run's budget
    text = _page(results, doc)
    assert "| 2 | max epochs | 1 |" in text
    assert "| 3 | 6 | 4 | not planned |" in text and "Not planned" in text.split("## Fig. 11")[1]


def test_a_run_interrupted_mid_training_resumes_from_its_last_epoch(dataset, tmp_path):
    """Training stopped after its first of two epochs (the checkpoint saved, the record not: here a finished
    one-epoch run whose record is gone): the next invocation goes on from that checkpoint and trains only the
    second epoch."""
    results, work = tmp_path / "results", tmp_path / "work"
    one = {**TINY, "models": ("dabnet-lite",), "studies": ("table5",), "budget_minutes": 1000.0, "max_epochs": 1}
    run_studies(dataset, results, params=StudiesParams(**one), work=work)
    (results / "runs" / f"{HEADLINE}.json").unlink()
    kept = torch.load(work / HEADLINE / "checkpoint.pt", weights_only=True)
    assert kept["epoch"] == 1
    report = run_studies(dataset, results, params=StudiesParams(**{**one, "max_epochs": 2}), work=work)
    assert report.ran == [HEADLINE]
    rec = read_json(results / "runs" / f"{HEADLINE}.json", "studies_run")
    assert (rec["resumed_from_epoch"], rec["epochs"], rec["stopped_by"]) == (1, 2, "max_epochs")
    assert rec["history"][0] == kept["history"][0]
    assert rec["train_seconds"] == pytest.approx(sum(h["wall_seconds"] for h in rec["history"]))


def test_report_only_rebuilds_the_committed_results_page(tmp_path):
    """``ctem studies --report-only`` on a copy of docs/results/ gives the committed docs/results.md (but for the
    comment naming the command that generates it, which issue 31 changed), without a dataset and without running
    anything: the copy's records are untouched."""
    committed = ROOT / "docs" / "results.md"
    results, doc = tmp_path / "results", tmp_path / "results.md"
    shutil.copytree(ROOT / "docs" / "results", results)
    before = {p.name: p.read_bytes() for p in (results / "runs").iterdir()}
    assert ctem_main(["-q", "studies", str(tmp_path / "no-dataset"), "--report-only", "--results", str(results),
                      "--doc", str(doc)]) == 0
    ours, theirs = doc.read_text().splitlines(), committed.read_text().splitlines()
    generated = [i for i, ln in enumerate(theirs) if ln.startswith("<!-- Generated by")]
    assert generated == [2] and ours[2].startswith("<!-- Generated by ctem studies") and "--report-only" in ours[2]
    assert ours[:2] + ours[3:] == theirs[:2] + theirs[3:]
    assert {p.name: p.read_bytes() for p in (results / "runs").iterdir()} == before
    # those records come from before equal budgets: the headline run (60 min) is a row of Tables V and IV, whose
    # other rows had 6.3 min, and the page says the tables compare budgets
    recs = [read_json(p, "studies_run") for p in sorted((results / "runs").glob("*.json"))]
    t5 = [r for r in recs if "table5" in r["tables"] and r["name"] != "dabnet-lite"]
    epochs = sorted(r["epochs"] for r in t5)
    assert len({r["time_limit_s"] for r in t5}) == 1
    warning = (f"**Not a comparison of networks: the rows had unequal budgets** ({len(t5)} rows: "
               f"{t5[0]['time_limit_s'] / 60:.1f} min, {epochs[0]}-{epochs[-1]} epochs; dabnet-lite: 60.0 min, 30 "
               "epochs)")
    line = next(ln for ln in ours if ln.startswith(warning))
    # it points to the yard's Table V at one budget below (not to the real-terrain sections), by an anchor there
    anchor = "the-synthetic-yard-every-run-at-one-budget-3-seeds-dataset-yard-quarter-table5"  # GitHub's, by hand
    assert line.endswith(f" Table V of the yard with every row at one budget: [`yard-quarter-table5`](#{anchor}) "
                         "below.")
    assert "## The synthetic yard, every run at one budget, 3 seed(s) (dataset): `yard-quarter-table5`" in ours
    assert "marsscapes`](" not in line
    assert any(ln.startswith("**Not a comparison of module counts") for ln in ours)
    for kind in ("learning_curve", "ratio_curve", "table5_val_curves", "confusion_dabnet-lite"):
        assert (results / f"{kind}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_command_rejects_bad_input(dataset, tmp_path, capsys):
    def fails(*args: str) -> str:
        capsys.readouterr()
        assert ctem_main(["studies", *args]) == 1, args
        err = " ".join(capsys.readouterr().err.split())
        assert err.count("error:") == 1 and "Traceback" not in err, err
        return err

    assert "DATASET is needed" in fails("--results", str(tmp_path / "r"))
    assert "--budget-minutes must be > 0, got -1" in fails(str(dataset), "--results", str(tmp_path / "r"),
                                                           "--budget-minutes", "-1")
    assert "unknown model(s) nonet" in fails(str(dataset), "--results", str(tmp_path / "r"), "--models", "nonet")
    assert "--studies must be one of table5, table4, fig11" in fails(str(dataset), "--results", str(tmp_path / "r"),
                                                                     "--studies", "table6")
    assert "--size must be HxW" in fails(str(dataset), "--results", str(tmp_path / "r"), "--size", "big")
    assert "--seeds must be comma-separated integers, got '0,x'" in fails(str(dataset), "--results",
                                                                           str(tmp_path / "r"), "--seeds", "0,x")
    assert "--seeds must name at least one seed" in fails(str(dataset), "--results", str(tmp_path / "r"),
                                                          "--seeds", ",")
    assert "--seeds must differ" in fails(str(dataset), "--results", str(tmp_path / "r"), "--seeds", "1,1")
    assert "unknown model(s) nonet" in fails(str(dataset), "--results", str(tmp_path / "r"), "--peer", "nonet")
    assert "studies.json: file not found" in fails("--report-only", "--results", str(tmp_path / "none"))
    assert not (tmp_path / "r").exists() and not (tmp_path / "none").exists()


def test_real_terrain_goals_judge_the_headline_model_against_the_colour_classifier():
    from ctem.seg.benchmark_plan import RunPlan
    from ctem.seg.studies.terrain_goals import marsscapes_goals

    classes = ["soil", "gravel", "bedrock", "rock", "background"]
    plans = [RunPlan("dabnet-lite", "dabnet-lite", (), 8, ("table5",), headline=True, seed=0),
             RunPlan("dabnet", "dabnet", (), 8, ("table5",), seed=0)]

    def rec(miou, iou, colour, minutes, epochs=30):
        return {"miou": miou, "iou": iou, "colour": {"miou": colour}, "train_seconds": 60 * minutes,
                "epochs": epochs}

    good = marsscapes_goals(plans, {"dabnet-lite": rec(0.70, [0.8, 0.45, 0.6, 0.5, 0.9], 0.2, 25)}, classes)
    assert [g["verdict"] for g in good] == ["met"] * 4
    assert good[2]["measured"] == "70.0 % vs 20.0 % (3.50x)"
    bad = marsscapes_goals(plans, {"dabnet-lite": rec(0.60, [0.8, 0.25, 0.6, None, 0.9], 0.3, 70)}, classes)
    assert [g["verdict"] for g in bad] == ["missed by 5.0 points", "missed by 15.0 points", "missed: 2.00x",
                                           "missed by 10.0 min"]
    assert bad[1]["measured"] == "lowest gravel 25.0 %" and "gravel 25.0 %" in bad[1]["outlook"]
    assert {g["verdict"] for g in marsscapes_goals(plans, {}, classes)} == {"not measured"}


def test_without_a_long_run_the_headline_goals_read_the_mean_of_dabnet_lites_seeds():
    """No long headline run, two DABNet-Lite seeds: the yard's and the real terrain's headline goals judge the mean
    of the seeds (with their spread), the per-class goal the mean IoU of each class, not the first seed's run."""
    from ctem.seg.benchmark_plan import RunPlan
    from ctem.seg.studies.goals import goals
    from ctem.seg.studies.terrain_goals import marsscapes_goals

    classes = ["soil", "gravel", "bedrock", "rock", "background"]
    plans = [RunPlan("dabnet-lite", "dabnet-lite", (), 8, ("table5",), headline=True, seed=0, group="dabnet-lite"),
             RunPlan("dabnet-lite-s1", "dabnet-lite", (), 8, ("table5",), seed=1, group="dabnet-lite")]

    def rec(miou, iou, colour, minutes):
        return {"miou": miou, "iou": iou, "colour": {"miou": colour}, "train_seconds": 60 * minutes, "epochs": 4,
                "history": []}

    records = {"dabnet-lite": rec(0.84, [0.9, 0.55, 0.8, 0.7, 0.9], 0.3, 20),
               "dabnet-lite-s1": rec(0.88, [0.9, 0.75, 0.8, None, 0.9], 0.34, 61)}
    yard = {g["goal"]: g for g in goals(plans, records, classes)}
    head = yard["DABNet-Lite test mIoU (mean of seeds)"]
    assert (head["measured"], head["verdict"]) == ("86.0 (84.0-88.0, 2 seeds) %", "met")  # the first seed: 84 %
    per_class = yard["DABNet-Lite every class IoU (means of seeds)"]
    assert per_class["measured"] == "lowest gravel 65.0 %" and per_class["verdict"] == "met"  # rock: 70, one seed
    mars = marsscapes_goals(plans, records, classes)
    assert mars[0]["measured"] == "86.0 (84.0-88.0, 2 seeds) %" and mars[0]["verdict"] == "met"
    assert mars[1]["measured"] == "lowest gravel 65.0 %"
    assert mars[2]["measured"] == "86.0 % vs 32.0 % (2.69x)"
    assert mars[3]["verdict"] == "missed by 1.0 min"  # the longest seed's training
