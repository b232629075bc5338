"""`ctem demo` runs every stage end to end and leaves the pictures, dataset and reports a user looks at."""

from ctem.cli import main
from ctem.io.schema import read_json
from ctem.splits import validate_dataset


def test_demo_runs_every_stage(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", str(out)]) == 0
    for picture in ("overview.png", "propagation.png", "partial.png"):
        assert (out / picture).stat().st_size > 10_000, picture
    assert validate_dataset(out / "dataset") == []
    bench = read_json(out / "benchmark" / "benchmark.json", "benchmark")
    assert [r["model"] for r in bench["runs"]] == ["dabnet-lite"]
    assert "Toy budget" in (out / "benchmark" / "table.md").read_text()
    assert (out / "properties" / "fit" / "properties.json").is_file()
    assert any((out / "properties" / "routes").iterdir())
    err = capsys.readouterr().err
    assert "everything is in" in err
    # a second run refuses to overwrite, and says so
    assert main(["demo", str(out)]) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err
