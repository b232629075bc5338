"""import-rgbd / import-images --manifest FILE: many sources, one task each (locally or on a Dask cluster), the
same bytes as importing each source alone, a bad row named by file and line, and a failed run that leaves the
collection as it was."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import tree
from test_import_images import make_set
from test_import_rgbd import make_tum

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.importers import import_rgbd
from ctem.io.importers.batch import import_images_manifest, import_rgbd_manifest
from ctem.io.importers.images import import_images
from ctem.io.importers.params import ImportImagesParams, ImportRgbdParams
from ctem.io.layout import Collection

pytestmark = pytest.mark.usefixtures("no_cluster_env")


def same_files(expected: dict[str, bytes], got: dict[str, bytes]) -> None:
    assert sorted(got) == sorted(expected)
    differ = [name for name in expected if expected[name] != got[name]]
    assert not differ, f"{len(differ)} file(s) differ, e.g. {differ[:5]}"


def siblings(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def rgbd(tmp_path_factory):
    """Two TUM sources, their manifest (one source relative to it) and the collection of single imports."""
    base = tmp_path_factory.mktemp("rgbd")
    a, b = make_tum(base / "src" / "seq_a", n=5), make_tum(base / "src" / "seq_b", n=4)
    manifest = base / "sources.csv"
    manifest.write_text(f"# two recordings\ntrial,source,format\nta,src/seq_a,tum\ntb,{b},\n")
    single = base / "single"
    import_rgbd(a, single, "ta", params=ImportRgbdParams(format="tum", max_dt=0.02))
    import_rgbd(b, single, "tb", params=ImportRgbdParams(format="tum", max_dt=0.02))
    return manifest, tree(single)


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    base = tmp_path_factory.mktemp("images")
    make_set(base / "set one")
    make_set(base / "two", sizes=(("x", 40, 40), ("y", 20, 30)))
    manifest = base / "sets.csv"
    manifest.write_text(f"trial,source\n,set one\nsecond,{base / 'two'}\n")
    single = base / "single"
    params = ImportImagesParams(tile=(32, 32))
    import_images(base / "set one", single, params=params, class_map=base / "map.json")
    import_images(base / "two", single, "second", params=params, class_map=base / "map.json")
    return manifest, tree(single)


def test_rgbd_manifest_gives_the_bytes_of_single_imports(rgbd, tmp_path):
    manifest, single = rgbd
    coll = tmp_path / "coll"
    assert main(["-q", "import-rgbd", "--manifest", str(manifest), str(coll), "--format", "tum",
                 "--max-dt", "0.02"]) == 0
    same_files(single, tree(coll))
    assert siblings(tmp_path) == ["coll"]


def test_images_manifest_gives_the_bytes_of_single_imports(images, tmp_path):
    manifest, single = images
    coll = tmp_path / "coll"
    assert main(["-q", "import-images", "--manifest", str(manifest), str(coll), "--tile", "32x32",
                 "--class-map", str(manifest.parent / "map.json")]) == 0
    same_files(single, tree(coll))


def test_manifests_on_a_cluster_give_the_same_bytes(client, rgbd, images, tmp_path):
    import distributed

    manifest, single = rgbd
    with distributed.get_task_stream(client=client) as stream:
        assert main(["-q", "import-rgbd", "--manifest", str(manifest), str(tmp_path / "rgbd"), "--format", "tum",
                     "--max-dt", "0.02", "--cluster", client.scheduler.address]) == 0
    same_files(single, tree(tmp_path / "rgbd"))
    assert sum(str(t["key"]).startswith("ctem-import") for t in stream.data) == 2
    manifest, single = images
    params = ImportImagesParams(tile=(32, 32), cluster=client.scheduler.address)
    report = import_images_manifest(manifest, tmp_path / "images", params=params,
                                    class_map=manifest.parent / "map.json")
    assert [r.trial for r in report.trials] == ["set_one", "second"]
    same_files(single, tree(tmp_path / "images"))


@pytest.mark.parametrize(("text", "says"), [
    ("trial,source,format\nta,src/seq_a,tum\nta,src/seq_a,tum\n", "line 3: trial 'ta' is also on line 2"),
    ("trial,source,format\nta,src/nowhere,tum\n", "line 2: source "),
    ("trial,source,format\nbad id,src/seq_a,tum\n", "line 2: trial id 'bad id' is not valid"),
    ("trial,source,format\nta,src/seq_a,nope\n", "line 2 (trial ta): option format must be one of"),
    ("trial,source,format\nta,src/seq_a,tum,extra\n", "line 2: 4 cell(s), the header has 3"),
    ("trial,src\nta,src/seq_a\n", "line 1: unknown column 'src'"),
    ("trial,source\nta,src/seq_a\n", "line 2: the format is empty and no default format was given"),
    ("trial,source,format\n", "lists no source"),
])
def test_a_bad_row_is_named_by_file_and_line(rgbd, tmp_path, text, says):
    manifest = rgbd[0].parent / f"bad-{abs(hash(text))}.csv"
    manifest.write_text(text)
    with pytest.raises(CtemError) as e:
        import_rgbd_manifest(manifest, tmp_path / "coll")
    assert str(e.value).startswith(str(manifest)) and says in str(e.value)
    assert "\n" not in str(e.value) and not (tmp_path / "coll").exists()


def test_an_option_of_another_format_is_named_with_its_row(rgbd, tmp_path):
    with pytest.raises(CtemError, match=r"line 3 \(trial ta\): option rate is not an option of format tum"):
        import_rgbd_manifest(rgbd[0], tmp_path / "coll", options={"rate": 30.0, "format": "tum"})
    assert main(["-q", "import-rgbd", "--manifest", str(rgbd[0]), str(tmp_path / "c"), "--workers", "0"]) == 1


def test_a_failing_source_leaves_the_collection_as_it_was(rgbd, tmp_path, capsys):
    manifest, _ = rgbd
    src = manifest.parent / "src"
    broken = make_tum(tmp_path / "broken", n=3)
    (broken / "groundtruth.txt").write_text("# no poses\n")
    coll = tmp_path / "coll"
    import_rgbd(src / "seq_a", coll, "old", params=ImportRgbdParams(format="tum"))
    before = tree(coll)
    bad = tmp_path / "bad.csv"
    bad.write_text(f"trial,source,format\nnew,{src / 'seq_b'},tum\nbroken,{broken},tum\n")
    assert main(["-q", "import-rgbd", "--manifest", str(bad), str(coll)]) == 1
    assert "trial broken" in capsys.readouterr().err
    same_files(before, tree(coll))  # no new trial, no temporary folder left
    # a new collection is not created at all
    assert main(["-q", "import-rgbd", "--manifest", str(bad), str(tmp_path / "fresh")]) == 1
    assert siblings(tmp_path) == ["bad.csv", "broken", "coll"]
    # an existing trial is refused before any work, and replaced with --overwrite
    again = tmp_path / "again.csv"
    again.write_text(f"trial,source,format\nold,{src / 'seq_b'},tum\n")
    with pytest.raises(CtemError, match=r"line 2 \(trial old\): .*already exists"):
        import_rgbd_manifest(again, coll)
    import_rgbd_manifest(again, coll, overwrite=True)
    fresh = tmp_path / "fresh_single"
    import_rgbd(src / "seq_b", fresh, "old", params=ImportRgbdParams(format="tum"))
    same_files(tree(fresh), tree(coll))


def test_manifest_and_src_are_exclusive(rgbd, tmp_path):
    manifest = rgbd[0]
    assert main(["-q", "import-rgbd", "--manifest", str(manifest), str(manifest.parent / "src" / "seq_a"),
                 str(tmp_path / "c")]) == 1
    assert main(["-q", "import-rgbd", str(manifest.parent / "src" / "seq_a"), str(tmp_path / "c"),
                 "--format", "tum"]) == 1  # --trial is needed without a manifest
    assert not (tmp_path / "c").exists()


def test_one_folder_makes_several_trials_by_file_name_pattern(tmp_path):
    """The images_glob column: trials by groups of file names (MarsScapes' SOL_N panoramas by groups of sols);
    an empty cell takes the option; a pattern that matches nothing names the row's folder and the pattern."""
    make_set(tmp_path / "set", sizes=(("122_1", 20, 20), ("123_1", 20, 20), ("340_1", 20, 20), ("341_2", 20, 20)))
    manifest = tmp_path / "groups.csv"
    manifest.write_text("trial,source,images_glob\nearly,set,12?_*.png\nlate,set,\n")
    coll = tmp_path / "coll"
    assert main(["-q", "import-images", "--manifest", str(manifest), str(coll), "--images-glob", "34?_*.png",
                 "--class-map", str(tmp_path / "map.json")]) == 0
    c = Collection.open(coll)
    got = {t: [f["color"] for f in json.loads((coll / "trials" / t / "import.json").read_text())["frames"]]
           for t in ("early", "late")}
    assert got == {"early": ["images/122_1.png", "images/123_1.png"], "late": ["images/340_1.png", "images/341_2.png"]}
    assert c.trial("early").frames_in("annotations") == [0, 1]
    with pytest.raises(CtemError, match=r"no images named 9\?\?_\*\.png \(images_glob\)"):
        import_images(tmp_path / "set", tmp_path / "other", params=ImportImagesParams(images_glob="9??_*.png"),
                      class_map=tmp_path / "map.json")
    assert not (tmp_path / "other").exists()
