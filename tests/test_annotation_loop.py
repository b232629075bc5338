"""The annotation loop: export-annotation (CVAT, LabelMe, folder, task.json), review-queue (the doubt score),
corrections back through import-annotations (key frames, annotations.json), one round that pays."""

from __future__ import annotations

import json
import shutil
import zipfile

import numpy as np
import pytest
from PIL import Image
from scipy.stats import spearmanr

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.exporters import ExportParams, export_annotation
from ctem.io.importers.annotations import import_annotations
from ctem.io.labels import read_label
from ctem.io.layout import Collection
from ctem.io.schema import read_json
from ctem.labels.review import (
    FLAG_DOUBT,
    ReviewParams,
    correct_from_ground_truth,
    even_frames,
    flagged_frames,
    frame_scores,
    label_doubt,
    repropagate,
    review_round,
    run_review,
)
from ctem.stage import ParamError

FRAMES, KEY_EVERY = 60, 20
T0, T1 = "trial_000", "trial_001"


@pytest.fixture(scope="module")
def yard(tmp_path_factory):
    """2 trials x 60 frames at 160x90, a key every 20 frames, propagated and ranked (do not change it: copy)."""
    root = tmp_path_factory.mktemp("loop") / "yard"
    assert main(["-q", "synth", str(root), "--trials", "2", "--frames", str(FRAMES), "--height", "90", "--width",
                 "160", "--seed", "0", "--key-every", str(KEY_EVERY)]) == 0
    assert main(["-q", "propagate-labels", str(root)]) == 0
    assert main(["-q", "review-queue", str(root), "--top", "3"]) == 0
    return root


@pytest.fixture()
def coll(yard, tmp_path):
    root = tmp_path / "coll"
    shutil.copytree(yard, root)
    return root


def _trial(root, t=T0):
    return Collection.open(root).trial(t)


def _unzip(path, to):
    with zipfile.ZipFile(path) as z:
        z.extractall(to)
    return to


# --- the doubt score ----------------------------------------------------------------------------------------
def test_doubt_ranks_what_is_really_wrong(yard, capsys):
    doubt, deficit = [], []
    for t in (T0, T1):
        review = read_json(_trial(yard, t).dir / "review.json", "review")
        keys = set(_trial(yard, t).frames_in("annotations"))
        frames = review["frames"]
        assert [f["rank"] for f in frames] == list(range(1, len(frames) + 1))
        assert sorted(f["frame"] for f in frames) == [i for i in range(FRAMES) if i not in keys]
        assert all(f["reasons"] for f in frames)
        scores = frame_scores(yard, t)
        doubt += [f["doubt"] for f in frames]
        deficit += [scores[f["frame"]]["deficit"] for f in frames]
    doubt, deficit = np.array(doubt), np.array(deficit)
    rho = spearmanr(doubt, deficit)[0]
    top = np.argsort(-doubt, kind="stable")[: int(round(0.1 * len(doubt)))]
    ratio = deficit[top].mean() / deficit.mean()
    print(f"Spearman {rho:.3f}, top 10 % / mean deficit {ratio:.2f}")
    assert rho >= 0.6
    assert ratio >= 2.0


def test_flags_say_draw_me_by_coverage_and_correct_me_by_the_doubt_about_labels(yard):
    """A frame is flagged when it is labelled over less than the coverage target, or when the doubt about the
    labels it has (its doubt without the unlabelled share) reaches FLAG_DOUBT; an unlabelled share alone above the
    coverage target is no reason (it used to be: the loop then drew frames that met the target)."""
    def entry(frame, unlabelled, rest):
        return {"frame": frame, "doubt": unlabelled + rest, "coverage": 1.0 - unlabelled,
                "terms": {"unlabelled": unlabelled}}

    queue = [entry(1, 0.10, 0.05), entry(2, 0.04, 0.15), entry(3, 0.01, FLAG_DOUBT), entry(4, 0.0, 0.0)]
    assert label_doubt(queue[1]) == pytest.approx(0.15)
    assert flagged_frames(queue) == [1, 3]
    assert flagged_frames(queue, coverage=0.97) == [1, 2, 3]
    # on the yard's queues: the labelled share of each frame read from its PNG, against the rule
    for t in (T0, T1):
        review = read_json(_trial(yard, t).dir / "review.json", "review")
        want = []
        for f in review["frames"]:
            labelled = float(np.mean(read_label(_trial(yard, t).frame_path("labels", f["frame"])) != 255))
            assert f["coverage"] == pytest.approx(labelled, abs=1e-6)
            if labelled < 0.95 or f["doubt"] - f["terms"]["unlabelled"] >= FLAG_DOUBT:
                want.append(f["frame"])
        assert flagged_frames(review["frames"]) == want
        assert [f["frame"] for f in review["frames"] if f["flag"]] == want
        assert all(f["flag"] == ("draw" if f["coverage"] < 0.95 else "correct") for f in review["frames"] if f["flag"])


def test_review_queue_says_which_frames_need_a_person_and_when_a_trial_is_done(coll, capsys):
    assert main(["-q", "review-queue", str(coll), "--trial", T0, "--overwrite"]) == 0
    flagged = run_review(coll, params=ReviewParams(), trials=[T0], overwrite=True).trials[0].flagged
    line = capsys.readouterr().out.strip()
    assert flagged and line.endswith(f"; {len(flagged)} need a person ({len(flagged)} draw, 0 correct)"), line
    assert main(["-q", "review-queue", str(coll), "--trial", T0, "--overwrite", "--coverage", "0.5",
                 "--flag-doubt", "5"]) == 0
    assert capsys.readouterr().out.strip().endswith(
        "; done: every frame labelled over 50% of it, no doubt about its labels reaching 5")
    assert main(["-q", "review-queue", str(coll), "--overwrite", "--coverage", "1.5"]) == 1
    assert "--coverage must be <= 1, got 1.5" in capsys.readouterr().err


def test_review_queue_options_and_refusals(coll, capsys):
    assert main(["-q", "review-queue", str(coll), "--top", "0"]) == 1
    assert "--top must be >= 1, got 0" in capsys.readouterr().err
    assert main(["-q", "review-queue", str(coll), "--spacing", "-1"]) == 1
    assert "--spacing must be >= 0" in capsys.readouterr().err
    assert main(["-q", "review-queue", str(coll)]) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    report = run_review(coll, params=ReviewParams(spacing=0), trials=[T0], overwrite=True)
    queue = report.trials[0].queue
    assert [f["doubt"] for f in queue] == sorted((f["doubt"] for f in queue), reverse=True)
    spaced = run_review(coll, params=ReviewParams(spacing=5), trials=[T0], overwrite=True).trials[0].queue
    first = [f["frame"] for f in spaced[:3]]
    assert all(abs(a - b) > 5 for a in first for b in first if a != b)
    (_trial(coll).folder("annotations") / "000030.png").write_bytes(_trial(coll).frame_path("labels", 30).read_bytes())
    with pytest.raises(CtemError, match=r"propagation\.json: field key_frames .* run ctem propagate-labels again"):
        run_review(coll, params=ReviewParams(), trials=[T0], overwrite=True)


# --- export and round trips ---------------------------------------------------------------------------------
def test_cvat_and_folder_round_trip_byte_for_byte(coll, tmp_path):
    t = _trial(coll)
    zpath = tmp_path / "task.zip"
    assert main(["-q", "export-annotation", str(coll), str(zpath), "--trial", T0, "--frames", "5,30-31,45",
                 "--format", "cvat"]) == 0
    again = tmp_path / "again.zip"
    export_annotation(coll, again, trial=T0, params=ExportParams(frames="5,30-31,45", format="cvat"))
    assert zpath.read_bytes() == again.read_bytes()  # same export, same bytes
    with zipfile.ZipFile(zpath) as z:
        names = set(z.namelist())
        labelmap = z.read("labelmap.txt").decode()
    stems = [f"{T0}_{k:06d}" for k in (5, 30, 31, 45)]
    for s in stems:
        for folder in ("JPEGImages", "SegmentationClass", "SegmentationObject"):
            assert f"{folder}/{s}.png" in names
    assert "ImageSets/Segmentation/default.txt" in names and "task.json" in names
    assert labelmap.splitlines()[1] == "background:0,0,0::"  # CVAT's "no label"
    assert "background (class):" in labelmap  # the collection's class of that name, renamed
    unpacked = _unzip(zpath, tmp_path / "unpacked")
    assert main(["-q", "import-annotations", str(unpacked), str(coll)]) == 0
    for k in (5, 30, 31, 45):
        assert t.frame_path("annotations", k).read_bytes() == t.frame_path("labels", k).read_bytes()
    prov = read_json(t.folder("annotations") / "annotations.json", "annotations")
    by_frame = {e["frame"]: e for e in prov["frames"]}
    task_id = read_json(unpacked / "task.json", "task")["task_id"]
    assert by_frame[30]["tool"] == "cvat" and by_frame[30]["task_id"] == task_id and by_frame[30]["changed"] == 0
    assert by_frame[0]["tool"] is None  # synth's key frame: made before provenance was kept
    assert prov["by_person"] == 4 and prov["key_frames"] == 4 + FRAMES // KEY_EVERY
    # folder: images and index PNGs
    folder = tmp_path / "folder_task"
    assert main(["-q", "export-annotation", str(coll), str(folder), "--trial", T0, "--frames", "12,50",
                 "--format", "folder"]) == 0
    assert sorted(p.name for p in (folder / "masks").iterdir()) == [f"{T0}_000012.png", f"{T0}_000050.png"]
    assert import_annotations(folder, coll, fmt="folder") == [12, 50]
    for k in (12, 50):
        assert t.frame_path("annotations", k).read_bytes() == t.frame_path("labels", k).read_bytes()


def test_labelme_round_trip_keeps_holes(coll, tmp_path):
    t = _trial(coll)
    review = read_json(t.dir / "review.json", "review")
    assert main(["-q", "export-annotation", str(coll), str(tmp_path / "lm"), "--trial", T0, "--frames", "review",
                 "--top", "4", "--format", "labelme"]) == 0
    frames = sorted(f["frame"] for f in review["frames"][:4])
    doc = json.loads((tmp_path / "lm" / f"{T0}_{frames[0]:06d}.json").read_text())
    assert doc["imagePath"] == f"{T0}_{frames[0]:06d}.png" and doc["imageHeight"] == 90
    assert {s["label"] for s in doc["shapes"]} >= {"__ignore__"}  # unlabelled holes drawn over their surroundings
    assert import_annotations(tmp_path / "lm", coll) == frames
    agree = labelled = 0
    for k in frames:
        want, got = read_label(t.frame_path("labels", k)), read_label(t.frame_path("annotations", k))
        lab = want != 255
        agree += int(np.count_nonzero(want[lab] == got[lab]))
        labelled += int(np.count_nonzero(lab))
    print(f"labelme round trip: {agree / labelled:.4%} of labelled pixels agree")
    assert agree / labelled >= 0.995


def test_datumaro_reads_the_cvat_zip(coll, tmp_path):
    dm = pytest.importorskip("datumaro")
    t = _trial(coll)
    zpath = tmp_path / "task.zip"
    export_annotation(coll, zpath, trial=T0, params=ExportParams(frames="7,33", format="cvat"))
    ds = dm.Dataset.import_from(str(_unzip(zpath, tmp_path / "dm")), "voc_segmentation")
    names = [c.name for c in ds.categories()[dm.AnnotationType.label]]
    classes = Collection.open(coll).classes
    assert names == ["background"] + [("background (class)" if n == "background" else n) for n in classes.names]
    seen = set()
    for item in ds:
        k = int(item.id.rsplit("_", 1)[1])
        seen.add(k)
        label = np.full((90, 160), 255, np.uint8)
        for ann in item.annotations:
            if ann.type == dm.AnnotationType.mask:
                name = names[ann.label]
                label[ann.image.astype(bool)] = classes.id_of("background" if name == "background (class)" else name)
        assert np.array_equal(label, read_label(t.frame_path("labels", k)))
    assert seen == {7, 33}


def test_export_selections_and_refusals(coll, tmp_path, capsys):
    t = _trial(coll)
    r = export_annotation(coll, tmp_path / "keys", trial=T0, params=ExportParams(frames="keys", format="folder",
                                                                                  prelabel="none"))
    assert r.frames == [0, 20, 40] and not (tmp_path / "keys" / "masks").exists()
    with pytest.raises(CtemError, match=r"keyframe_plan\.json: file not found: run ctem plan-keyframes first"):
        export_annotation(coll, tmp_path / "p", trial=T0, params=ExportParams(frames="plan"))
    with pytest.raises(ParamError, match="frames must be plan, review, flagged, keys, all or a list"):
        ExportParams(frames="3,x")
    # the frames the review queue says need a person, in queue order, at most --top; none: the trial is done
    queue = run_review(coll, params=ReviewParams(), trials=[T0], overwrite=True).trials[0].queue
    flagged = [f["frame"] for f in queue if f["flag"]]
    r = export_annotation(coll, tmp_path / "flagged", trial=T0, params=ExportParams(frames="flagged", top=3,
                                                                                     format="folder"))
    assert len(flagged) > 3 and r.frames == sorted(flagged[:3])
    run_review(coll, params=ReviewParams(coverage=0.01, flag_doubt=9.0), trials=[T0], overwrite=True)
    assert main(["-q", "export-annotation", str(coll), str(tmp_path / "none.zip"), "--trial", T0, "--frames",
                 "flagged"]) == 1
    assert f"review.json: no frame needs a person: trial {T0} is done" in capsys.readouterr().err
    assert not (tmp_path / "none.zip").exists()
    assert main(["-q", "export-annotation", str(coll), str(tmp_path / "x.zip"), "--trial", T0, "--frames",
                 "3,70"]) == 1
    assert "--frames frame 70 is not in the trial (frames 0..59)" in capsys.readouterr().err
    assert main(["-q", "export-annotation", str(coll), str(tmp_path / "x.zip"), "--trial", T0, "--format",
                 "coco"]) == 1
    assert "--format must be one of cvat, labelme, folder" in capsys.readouterr().err
    assert main(["-q", "export-annotation", str(coll), str(tmp_path / "keys"), "--trial", T0, "--format",
                 "folder"]) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    shutil.rmtree(t.folder("labels"))
    with pytest.raises(CtemError, match=r"labels/000003\.png: file not found: no propagated labels for frame 3"):
        export_annotation(coll, tmp_path / "y.zip", trial=T0, params=ExportParams(frames="3"))
    assert not (tmp_path / "y.zip").exists()


# --- bad input: one line naming the file, nothing written ----------------------------------------------------
def _snapshot(t):
    return {p.name: p.read_bytes() for p in sorted(t.folder("annotations").iterdir())}


def test_bad_tasks_are_refused_and_change_nothing(coll, tmp_path):
    t = _trial(coll)
    before = _snapshot(t)
    zpath = tmp_path / "task.zip"
    export_annotation(coll, zpath, trial=T0, params=ExportParams(frames="10,25", format="cvat"))

    def variant(name, edit):
        root = _unzip(zpath, tmp_path / name)
        edit(root)
        return root

    mask = f"SegmentationClass/{T0}_000010.png"
    # a mask of the wrong size
    bad = variant("size", lambda r: Image.open(r / mask).resize((80, 45), Image.NEAREST).save(r / mask))
    with pytest.raises(CtemError, match=rf"{T0}_000010\.png: mask is 80x45 \(WxH\) but frame 10 is 160x90"):
        import_annotations(bad, coll)

    # a colour not in labelmap.txt
    def paint(r):
        a = np.asarray(Image.open(r / mask).convert("RGB")).copy()
        a[3, 4] = (1, 2, 3)
        Image.fromarray(a).save(r / mask)

    with pytest.raises(CtemError, match=r"000010\.png: colour 1,2,3 at pixel \(x 4, y 3\) is not in .*labelmap\.txt"):
        import_annotations(variant("colour", paint), coll)
    # task.json missing, or altered
    with pytest.raises(CtemError, match=r"nomask: no task\.json"):
        import_annotations(variant("nomask", lambda r: (r / "task.json").unlink()), coll)

    def alter(r):
        obj = json.loads((r / "task.json").read_text())
        obj["files"][0]["frame"] = 11
        (r / "task.json").write_text(json.dumps(obj))

    with pytest.raises(CtemError, match=r"task\.json: altered since ctem export-annotation wrote it"):
        import_annotations(variant("altered", alter), coll)
    # a frame from another recording: trial_001's image in trial_000's task, a file the task does not list
    other = tmp_path / "other.zip"
    export_annotation(coll, other, trial=T1, params=ExportParams(frames="10", format="cvat"))
    with zipfile.ZipFile(other) as z:
        img = z.read(f"JPEGImages/{T1}_000010.png")
        msk = z.read(f"SegmentationClass/{T1}_000010.png")

    def swap_image(r):
        (r / f"JPEGImages/{T0}_000010.png").write_bytes(img)

    with pytest.raises(CtemError, match=rf"JPEGImages/{T0}_000010\.png: not the image of frame 10 that the task "
                                        "exported"):
        import_annotations(variant("image", swap_image), coll)
    with pytest.raises(CtemError, match=rf"{T1}_000010\.png: not a file of task .*another task or recording"):
        import_annotations(variant("stray", lambda r: (r / f"SegmentationClass/{T1}_000010.png").write_bytes(msk)),
                           coll)
    # the whole task against another recording: trial_001 renamed trial_000
    swapped = tmp_path / "swapped"
    shutil.copytree(coll, swapped)
    shutil.rmtree(swapped / "trials" / T0)
    (swapped / "trials" / T1).rename(swapped / "trials" / T0)
    with pytest.raises(CtemError, match=r"task\.zip:task\.json: the task was exported from another recording"):
        import_annotations(zpath, swapped)
    assert _snapshot(t) == before


# --- corrections become key frames; one round pays --------------------------------------------------------
def test_corrections_become_keys_and_the_round_pays(coll, tmp_path):
    t = _trial(coll)
    queue = [f["frame"] for f in read_json(t.dir / "review.json", "review")["frames"][:2]]
    assert correct_from_ground_truth(coll, T0, queue, tmp_path / "w1") == sorted(queue)
    prov = {e["frame"]: e for e in read_json(t.folder("annotations") / "annotations.json", "annotations")["frames"]}
    assert all(prov[k]["tool"] == "folder" and prov[k]["changed"] > 0 for k in queue)
    for k in queue:
        assert np.array_equal(read_label(t.frame_path("annotations", k)), read_label(t.frame_path("ground_truth", k)))
    # a key frame is replaced only with overwrite
    export_annotation(coll, tmp_path / "again", trial=T0, params=ExportParams(frames=str(queue[0]), format="folder"))
    with pytest.raises(CtemError, match=rf"frame {queue[0]} is already a key frame .* pass --overwrite"):
        import_annotations(tmp_path / "again", coll)
    assert import_annotations(tmp_path / "again", coll, overwrite=True) == [queue[0]]
    repropagate(coll, [T0])
    assert read_json(t.dir / "propagation.json", "propagation")["key_frames"] == sorted([0, 20, 40, *queue])
    # one round on the other trial: the queue's frames against the same number evenly spaced
    even = tmp_path / "even"
    shutil.copytree(coll, even)
    r = review_round(coll, tmp_path / "w2", top=2, trials=[T1])
    e = review_round(even, tmp_path / "w3", top=2, trials=[T1],
                     frames={T1: even_frames(FRAMES, [0, 20, 40], 2)})
    print(f"round: queue {r.before:.4f} -> {r.after:.4f}, evenly spaced {e.before:.4f} -> {e.after:.4f}")
    assert r.gain > 0 and r.gain >= e.gain
