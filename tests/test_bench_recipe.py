"""tools/bench_recipe.py's table: run records below a folder grouped by their recipe, each recipe's seeds with
their mean, spread and per-class mean IoU."""

import json
from pathlib import Path

from tools_fixtures import load_tool


def _tool():
    return load_tool("bench_recipe")


def _record(folder: Path, name: str, seed: int, miou: float, iou: list, *, size=(256, 256), c=10.0, augment=True,
            model="dabnet-lite", crop=None, init=None) -> None:
    (folder / "runs").mkdir(parents=True, exist_ok=True)
    (folder / "studies.json").write_text(json.dumps({"dataset": {"classes": ["soil", "rock"]}}))
    spec = {"model": model, "size": list(size), "augment": augment, "seed": seed,
            **({"class_weight_c": c} if c != 1.1 else {}), **({"crop": list(crop)} if crop else {}),
            **({"init": init} if init else {})}
    (folder / "runs" / f"{name}.json").write_text(json.dumps({"spec": spec, "seed": seed, "miou": miou, "iou": iou,
                                                              "epochs": 10, "colour": {"miou": 0.3}}))


def test_the_table_groups_seeds_by_recipe_with_mean_spread_and_class_means(tmp_path):
    tool = _tool()
    _record(tmp_path / "base", "dabnet-lite", 0, 0.40, [0.5, 0.3])
    _record(tmp_path / "base", "dabnet-lite-s1", 1, 0.50, [0.7, None])
    _record(tmp_path / "more" / "paper", "dabnet-lite", 2, 0.45, [0.6, 0.2], c=1.1)  # any depth below the folder
    _record(tmp_path / "other", "dabnet", 0, 0.99, [1.0, 1.0], model="dabnet")  # another model: not a recipe's row
    _record(tmp_path / "odd", "dabnet-lite", 0, 0.99, [1.0, 1.0], size=(128, 128))  # no recipe of the table
    _record(tmp_path / "crop", "dabnet-lite", 1, 0.55, [0.8, 0.4], size=(512, 512), crop=(256, 256))
    _record(tmp_path / "uncropped", "dabnet-lite", 0, 0.99, [1.0, 1.0], size=(512, 512))  # 512 without a crop: none
    _record(tmp_path / "init", "dabnet-lite", 0, 0.60, [0.9, 0.5], init="0123456789abcdef")  # the base, from weights
    lines = tool.table(tmp_path)
    assert lines[0].startswith("| recipe (DABNet-Lite, 10 epochs) |") and lines[0].endswith("| soil | rock | "
                                                                                           "colour classifier |")
    rows = {ln.split(" | ")[0][2:]: ln.split(" | ")[1:] for ln in lines[2:]}
    assert list(rows) == ["256x256, c = 10, augmentation (the base)", "c = 1.1 (the paper's class weights)",
                          "512x512 (the tiles' own scale), 256x256 random crops",
                          "the base, started from --init's weights"]
    assert rows["256x256, c = 10, augmentation (the base)"][:4] == ["0: 40.0, 1: 50.0", "45.0 (40.0-50.0)", "60.0",
                                                                    "30.0"]  # rock: the one seed that has it
    assert rows["c = 1.1 (the paper's class weights)"][:2] == ["2: 45.0", "45.0"]
    assert rows["512x512 (the tiles' own scale), 256x256 random crops"][:2] == ["1: 55.0", "55.0"]
    assert rows["the base, started from --init's weights"][:2] == ["0: 60.0", "60.0"]


def test_the_init_recipe_needs_a_checkpoint():
    tool = _tool()
    assert tool.settings("init", Path("c.pt"))["init"] == "c.pt"
    assert "init" not in tool.settings("base", Path("c.pt"))
    try:
        tool.settings("init", None)
    except SystemExit as e:
        assert "--init" in str(e)
    else:
        raise AssertionError("the init recipe ran without a checkpoint")


def test_an_unknown_recipe_is_one_error_line(capsys):
    assert _tool().main(["--results", "x", "--table-only", "--recipes", "base,bigger"]) == 1
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "bigger" in err and "Traceback" not in err
