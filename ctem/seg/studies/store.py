"""The store of finished runs (``RESULTS/runs/<run>.json``) and the provenance recorded with them: the dataset's
fingerprint, the git commit and the date."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ctem.io.schema import read_json
from ctem.seg.benchmark_plan import RunPlan


def git_commit(start: Path | str | None = None) -> str | None:
    """The commit of HEAD of the repository containing ``start`` (default: ctem's source), read from ``.git``
    (HEAD, the ref's file or ``packed-refs``; a worktree's ``.git`` file is followed); None where there is none."""
    start = Path(start) if start is not None else Path(__file__).resolve().parent
    for folder in (start, *start.parents):
        dot = folder / ".git"
        if dot.is_file():
            text = dot.read_text().strip()
            if text.startswith("gitdir:"):
                gitdir = (folder / text[len("gitdir:"):].strip()).resolve()
                common = gitdir / "commondir"
                base = (gitdir / common.read_text().strip()).resolve() if common.is_file() else gitdir
                return _read_head(gitdir, base)
            return None
        if dot.is_dir():
            return _read_head(dot, dot)
    return None


def _read_head(gitdir: Path, common: Path) -> str | None:
    try:
        head = (gitdir / "HEAD").read_text().strip()
    except OSError:
        return None
    if not head.startswith("ref:"):
        return head if _is_sha(head) else None
    ref = head[len("ref:"):].strip()
    for base in (gitdir, common):
        path = base / ref
        if path.is_file():
            sha = path.read_text().strip()
            return sha if _is_sha(sha) else None
    packed = common / "packed-refs"
    if packed.is_file():
        for line in packed.read_text().splitlines():
            parts = line.split()
            if len(parts) == 2 and parts[1] == ref and _is_sha(parts[0]):
                return parts[0]
    return None


def _is_sha(text: str) -> bool:
    return len(text) in (40, 64) and all(c in "0123456789abcdef" for c in text.lower())


def now() -> str:
    """The time now (UTC), to the second, as ISO 8601 text with a Z."""
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def dataset_fingerprint(root: Path) -> str:
    """A digest of the dataset's classes.json, splits.json and stats.json: which dataset the runs used."""
    h = hashlib.sha256()
    for name in ("classes.json", "splits.json", "stats.json"):
        p = root / name
        h.update(name.encode())
        h.update(p.read_bytes() if p.is_file() else b"")
    return h.hexdigest()[:16]


def normalise(obj: Any) -> Any:
    """``obj`` as JSON reads it back (tuples as lists, keys as text): what a stored record is compared with."""
    return json.loads(json.dumps(obj))


def record_path(results: Path, name: str) -> Path:
    return results / "runs" / f"{name}.json"


def read_records(results: Path, plans: Sequence[RunPlan]) -> dict[str, dict[str, Any]]:
    """The stored records of ``plans`` that exist (validated)."""
    out = {}
    for p in plans:
        path = record_path(results, p.name)
        if path.is_file():
            out[p.name] = read_json(path, "studies_run")
    return out
