"""What every stage is made of: one frozen parameters dataclass and one report dataclass.

A stage (propagate-labels, make-partial, build-splits, ...) is

* a **parameters** dataclass, subclass of :class:`Params`, whose fields are declared with :func:`param`: each
  field owns its default, its check (range, finiteness, choices) and its one-line documentation, defined once.
  The instance checks itself when it is made, so a library caller and the command line get the same errors,
  naming the parameter (:class:`ParamError`); cross-field checks go in :meth:`Params.cross_check`;
* one **library function** that takes the parameters (keyword-only) and returns a **report**, a subclass of
  :class:`Report`: the data that the stage's JSON file holds, with nothing printed;
* a **command** in ``ctem/cli/`` whose options are built from the parameters' fields
  (:func:`ctem.cli.options.option`: the same name with ``-`` for ``_``, the same default and help), that makes
  the parameters, calls the function and renders the report.

Example::

    @dataclass(frozen=True)
    class ThinParams(Params):
        min_translation: float = param(0.05, "Metres the camera must move to keep a frame.", ge=0)
        mode: str = param("pose", "How frames are compared.", choices=("pose", "image"))
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ctem.errors import CtemError

_P = typing.TypeVar("_P", bound="Params")


class ParamError(CtemError):
    """A parameter out of its range. ``param`` is the field's name (``max_keys``): the command line shows it as
    its option (``--max-keys``), the library as the field; the rest of the message serves both."""

    def __init__(self, param: str, message: str):
        self.param = param
        self.message = message
        super().__init__(f"{param} {message}")

    def render(self, name: str) -> str:
        """The message with the parameter called ``name`` (an option such as ``--max-keys``)."""
        return f"{name} {self.message}"


def param(
    default: Any = dataclasses.MISSING,
    doc: str = "",
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Sequence[Any] | None = None,
    finite: bool = True,
    optional: bool = False,
    record: bool = True,
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A parameter field: its default, its one-line documentation and its checks.

    ``ge``/``gt``/``le``/``lt`` bound a number (or every number of a tuple); numbers must be finite unless
    ``finite=False``; ``choices`` lists the admissible values; ``optional=True`` admits ``None`` (meaning: the
    default behaviour that ``doc`` describes); ``record=False`` keeps a field that changes how the work runs but
    not its result (``workers``) out of :meth:`Params.to_json`, so that reports stay byte-identical.
    """
    meta = {"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": tuple(choices) if choices else None,
            "finite": finite, "optional": optional, "json": record}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def same_as(params: type, name: str, *, doc: str | None = None, record: bool | None = None) -> Any:
    """A field declared like field ``name`` of another parameters class: the same default, checks and documentation
    (for a stage that shares parameters with another, as key-frame planning does with propagation). ``doc``
    rewords the documentation where the stage uses the value differently, ``record`` overrides whether
    :meth:`Params.to_json` writes it; the default and the checks stay the other class's."""
    f = field_of(params, name)
    meta = dict(f.metadata)
    if doc is not None:
        meta["doc"] = doc
    if record is not None:
        meta["json"] = record
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return dataclasses.field(default_factory=f.default_factory, metadata=meta)  # type: ignore[misc]
    return dataclasses.field(default=f.default, metadata=meta)


def _fmt(v: float) -> str:
    return f"{v:g}"


def check_value(name: str, value: Any, meta: dict[str, Any]) -> None:
    """Check one value against a field's metadata (see :func:`param`); raise :class:`ParamError`."""
    if value is None:
        if meta.get("optional"):
            return
        raise ParamError(name, "must be given")
    if meta.get("choices") is not None:
        values = value if isinstance(value, tuple) else (value,)
        bad = [v for v in values if v not in meta["choices"]]
        if bad:
            raise ParamError(name, f"must be one of {', '.join(str(c) for c in meta['choices'])}, "
                                   f"got {', '.join(repr(b) for b in bad)}")
    numbers = value if isinstance(value, tuple) else (value,)
    for v in numbers:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if meta.get("finite", True) and not math.isfinite(v):
            raise ParamError(name, f"must be a finite number, got {v}")
        if meta.get("ge") is not None and not v >= meta["ge"]:
            raise ParamError(name, f"must be >= {_fmt(meta['ge'])}, got {_fmt(v)}")
        if meta.get("gt") is not None and not v > meta["gt"]:
            raise ParamError(name, f"must be > {_fmt(meta['gt'])}, got {_fmt(v)}")
        if meta.get("le") is not None and not v <= meta["le"]:
            raise ParamError(name, f"must be <= {_fmt(meta['le'])}, got {_fmt(v)}")
        if meta.get("lt") is not None and not v < meta["lt"]:
            raise ParamError(name, f"must be < {_fmt(meta['lt'])}, got {_fmt(v)}")


@dataclasses.dataclass(frozen=True)
class Params:
    """Base of every stage's parameters: on construction, lists become tuples (the instance is frozen and
    hashable), each field is checked, then :meth:`cross_check` runs."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))
            if f.metadata:
                check_value(f.name, getattr(self, f.name), dict(f.metadata))
        self.cross_check()

    def cross_check(self) -> None:
        """Cross-field checks of a subclass (raise :class:`ParamError`); fields are already checked."""

    @classmethod
    def doc(cls, name: str) -> str:
        """The one-line documentation of field ``name``."""
        return field_of(cls, name).metadata.get("doc", "")

    @classmethod
    def default(cls, name: str) -> Any:
        """The default of field ``name`` (a factory is called)."""
        f = field_of(cls, name)
        if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            return f.default_factory()  # type: ignore[misc]
        return f.default

    def to_json(self) -> dict[str, Any]:
        """The parameters as JSON data (tuples as lists, paths as text), without ``record=False`` fields."""
        return {f.name: to_json(getattr(self, f.name)) for f in dataclasses.fields(self)
                if f.metadata.get("json", True)}

    @classmethod
    def from_json(cls: type[_P], data: Any, unknown: str = "error", **changes: Any) -> _P:
        """The parameters that :meth:`to_json` wrote (``from_json(p.to_json()) == p`` for fields it records; the
        others take their defaults or ``changes``). JSON lists become tuples and text becomes a path where the
        field holds a path; the instance checks itself as usual. Fields missing from ``data`` take their defaults
        (a file written before the field existed); a key that is no field of ``cls`` is a :class:`ParamError`, or,
        with ``unknown="ignore"``, left out (a record that holds more than the parameters); ``data`` that is no JSON
        object is a :class:`ParamError`."""
        if not isinstance(data, dict):
            raise ParamError(cls.__name__, f"must be given as a JSON object, got {type(data).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        extra = sorted(set(data) - set(fields))
        if extra and unknown != "ignore":
            raise ParamError(extra[0], f"is not a parameter of {cls.__name__}")
        hints = _type_hints(cls)
        values = {k: _from_json(v, hints.get(k)) for k, v in data.items() if k in fields}
        return cls(**{**values, **changes})


def _type_hints(cls: type) -> dict[str, Any]:
    """Each field's type, resolved (``from __future__ import annotations`` keeps them as text)."""
    try:
        return typing.get_type_hints(cls)
    except (NameError, TypeError):  # a name only a TYPE_CHECKING import binds: treat the field as plain JSON
        return {}


def _kinds(hint: Any) -> tuple[Any, ...]:
    """The types a hint admits (``Path | None`` -> (Path, NoneType))."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return tuple(a for arg in args for a in _kinds(arg))
    return (hint,)


def _from_json(value: Any, hint: Any) -> Any:
    """One JSON value as a field of type ``hint`` holds it: a JSON object as the dataclass the field holds (a
    dict field, such as builder options, keeps it as JSON wrote it), lists as tuples (nested too), text as a path
    for a path field."""
    kinds = _kinds(hint) if hint is not None else ()
    if isinstance(value, dict):
        for k in kinds:
            if isinstance(k, type) and dataclasses.is_dataclass(k):
                if issubclass(k, Params):
                    return k.from_json(value)
                sub = _type_hints(k)
                return k(**{n: _from_json(v, sub.get(n)) for n, v in value.items()})
        return value
    if isinstance(value, list):
        return tuple(_from_json(v, None) for v in value)
    if isinstance(value, str) and any(isinstance(k, type) and issubclass(k, Path) for k in kinds):
        return Path(value)
    return value


def field_of(cls: type, name: str) -> dataclasses.Field:
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f
    raise KeyError(f"{cls.__name__} has no parameter {name!r}")


def to_json(value: Any) -> Any:
    """Dataclasses, tuples, paths and enums as plain JSON data (dicts, lists, str, numbers)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if isinstance(value, Report):
            return value.to_json()
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, enum.Enum):
        return value.value
    return value


@dataclasses.dataclass
class Report:
    """Base of every stage's report: what the stage did, as data. Fields whose metadata says
    ``{"json": False}`` (paths of what was written, in-memory objects) stay out of :meth:`to_json`."""

    def to_json(self) -> dict[str, Any]:
        return {f.name: to_json(getattr(self, f.name)) for f in dataclasses.fields(self)
                if f.metadata.get("json", True)}


def not_in_json(default: Any = dataclasses.MISSING, default_factory: Any = dataclasses.MISSING) -> Any:
    """A report field that :meth:`Report.to_json` leaves out."""
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata={"json": False})
    return dataclasses.field(default=default, metadata={"json": False})


__all__ = ["ParamError", "Params", "Report", "check_value", "not_in_json", "param", "same_as", "to_json"]
