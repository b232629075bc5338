"""JSON files with JSON Schemas: every JSON ctem writes is validated on write and on read.

Schemas live in ``ctem/schemas/<name>.schema.json`` (also reachable as ``schemas/`` at the repo root).
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes


def schema_names() -> list[str]:
    """Names of all schemas shipped with ctem (file stem without ``.schema.json``)."""
    root = resources.files("ctem.schemas")
    return sorted(p.name[: -len(".schema.json")] for p in root.iterdir() if p.name.endswith(".schema.json"))


@functools.cache
def load_schema(name: str) -> dict[str, Any]:
    """The JSON Schema called ``name`` (e.g. ``"classes"``)."""
    path = resources.files("ctem.schemas") / f"{name}.schema.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CtemError(f"no schema named {name!r} (known: {', '.join(schema_names())})") from None


def validate(obj: Any, name: str, where: str = "<data>") -> None:
    """Validate ``obj`` against schema ``name``; raise CtemError naming ``where`` and the field at fault."""
    schema = load_schema(name)
    validator = jsonschema.Draft202012Validator(schema)
    error = jsonschema.exceptions.best_match(validator.iter_errors(obj))
    if error is not None:
        field = "/".join(str(p) for p in error.absolute_path) or "(root)"
        raise CtemError(f"{where}: field {field}: {error.message} (schema {name})")


def _default(o: Any) -> Any:
    # numpy scalars and arrays
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def dumps(obj: Any) -> str:
    """Deterministic JSON text (sorted keys are not used: key order is meaningful to readers)."""
    return json.dumps(obj, indent=2, default=_default, allow_nan=False) + "\n"


def write_json(path: Path | str, obj: Any, name: str) -> None:
    """Validate ``obj`` against schema ``name`` and write it atomically to ``path``."""
    obj = json.loads(dumps(obj))  # normalise numpy types before validating
    validate(obj, name, str(path))
    write_bytes(path, dumps(obj).encode())


def read_json(path: Path | str, name: str) -> Any:
    """Read ``path`` and validate it against schema ``name``."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text())
    except FileNotFoundError:
        raise CtemError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise CtemError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    validate(obj, name, str(path))
    return obj
