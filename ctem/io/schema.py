"""JSON files with JSON Schemas: every JSON ctem writes is validated on write and on read.

Schemas live in ``ctem/schemas/<name>.schema.json`` (also reachable as ``schemas/`` at the repo root).
"""

from __future__ import annotations

import functools
import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.inputs import read_bytes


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
    try:
        error = jsonschema.exceptions.best_match(validator.iter_errors(obj))
    except RecursionError:  # a hostile file nested a few hundred levels deep
        raise CtemError(f"{where}: nested too deeply to validate (schema {name})") from None
    if error is not None:
        field = "/".join(str(p) for p in error.absolute_path) or "(root)"
        message = " ".join(error.message.split())  # one line, however the data echoed in it looks
        message = message if len(message) <= 200 else message[:197] + "..."
        raise CtemError(f"{where}: field {field}: {message} (schema {name})")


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


def _non_finite(obj: Any, at: tuple[str, ...] = ()) -> tuple[tuple[str, ...], float] | None:
    """The path and value of the first number of ``obj`` that is not finite (JSON's ``1e400`` parses as inf,
    ``NaN`` and ``Infinity`` as themselves) or an integer beyond 64 bits, or None."""
    stack = [(at, obj)]
    while stack:
        where, o = stack.pop()
        if isinstance(o, float) and not math.isfinite(o):
            return where, o
        if isinstance(o, int) and not isinstance(o, bool) and abs(o) >= 2**63:  # no int64, nor a float beyond 1e308
            return where, o
        if isinstance(o, dict):
            stack.extend(((*where, str(k)), v) for k, v in reversed(list(o.items())))
        elif isinstance(o, list):
            stack.extend(((*where, str(i)), v) for i, v in reversed(list(enumerate(o))))
    return None


def read_json(path: Path | str, name: str) -> Any:
    """Read ``path`` (a regular file: :func:`ctem.io.inputs.regular_file`) and validate it against schema ``name``;
    a number that is not finite (``NaN``, ``Infinity``, ``1e400``) is an error naming its field."""
    path = Path(path)
    data = read_bytes(path, "JSON file")
    try:
        obj = json.loads(data)
    except json.JSONDecodeError as e:
        raise CtemError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    except (ValueError, RecursionError) as e:  # not UTF-8, an integer of thousands of digits, nesting too deep
        text = " ".join(str(e).split())[:120] or type(e).__name__
        raise CtemError(f"{path}: not valid JSON ({text})") from None
    bad = _non_finite(obj)
    if bad is not None:
        field = "/".join(bad[0]) or "(root)"
        field = field if len(field) <= 120 else field[:117] + "..."
        if isinstance(bad[1], int):
            raise CtemError(f"{path}: field {field}: an integer of {len(str(abs(bad[1])))} digits is out of range")
        raise CtemError(f"{path}: field {field}: {bad[1]} is not a finite number (NaN, Infinity or out of the "
                        "range of a double)")
    validate(obj, name, str(path))
    return obj
