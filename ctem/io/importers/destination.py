"""Where an importer writes: a trial folder of a collection, created atomically.

``trial_destination`` yields a fresh temporary folder; the importer writes the trial's files into it and,
when the ``with`` block ends without error, the folder becomes ``COLLECTION/trials/<trial>`` in one rename.
A collection that does not exist yet is created the same way (with ``classes.json`` and ``trials/``), so a
failed import leaves nothing behind. An existing trial is refused unless ``overwrite``: then the whole
trial folder is replaced (its label folders belonged to the old recording).
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from pathlib import Path

from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap, default_ctem
from ctem.io.layout import Collection

TRIAL_ID = re.compile(r"^[A-Za-z0-9._-]+$")


def check_trial_id(trial: str) -> str:
    """Raise CtemError unless ``trial`` is a valid trial id (letters, digits, '.', '_', '-')."""
    if not trial or not TRIAL_ID.match(trial) or trial.startswith("."):
        raise CtemError(f"trial id {trial!r} is not valid: use letters, digits, '.', '_' and '-' "
                        "(not starting with '.')")
    return trial


def trial_id_from_name(name: str) -> str:
    """A valid trial id made from a folder or file name (other characters become '_')."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "trial"
    return check_trial_id(out)


def collection_classes(collection: Path | str, classes_file: Path | str | None = None) -> ClassMap:
    """The class map a trial imported into ``collection`` will use.

    An existing collection keeps its own; ``classes_file`` must then be the same map (or absent). A new
    collection gets ``classes_file`` or the default CTEM map.
    """
    root = Path(collection)
    given = ClassMap.load(classes_file) if classes_file is not None else None
    if root.exists():
        have = Collection.open(root).classes
        if given is not None and given.to_json() != have.to_json():
            raise CtemError(f"{root}: the collection already has a class map ({root / 'classes.json'}) that "
                            f"differs from --classes {classes_file}; import into a new collection or drop --classes")
        return have
    return given if given is not None else default_ctem()


@contextlib.contextmanager
def trial_destination(
    collection: Path | str, trial: str, classes_file: Path | str | None = None, overwrite: bool = False
) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``collection/trials/<trial>`` on success (see module doc)."""
    check_trial_id(trial)
    root = Path(collection)
    classes = collection_classes(root, classes_file)
    if not root.exists():
        with atomic_dir(root) as tmp:
            classes.save(tmp / "classes.json")
            (tmp / "trials").mkdir()
            out = tmp / "trials" / trial
            out.mkdir()
            yield out
        return
    Collection.open(root)
    final = root / "trials" / trial
    if final.exists() and not overwrite:
        raise CtemError(f"{final}: trial {trial!r} already exists; pass --overwrite to replace it "
                        "(its recording and every label folder)")
    with atomic_dir(final, overwrite=True) as tmp:
        yield tmp
