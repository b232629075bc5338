"""Command-line options made from a stage's parameters (:mod:`ctem.stage`): the option is the field's name with
``-`` for ``_`` (``max_keys`` -> ``--max-keys``), its default and help are the field's. A command declares each
option once, in its signature, with the type the option parses::

    window: int = option(PropagationParams, "window"),
"""

from __future__ import annotations

import dataclasses
from typing import Any

import typer

from ctem.stage import Params, field_of

_UNSET: Any = object()


def flag(name: str) -> str:
    """The option of parameter ``name``: ``max_keys`` -> ``--max-keys``."""
    return "--" + name.replace("_", "-")


def option(params: type[Params], name: str, *aliases: str, default: Any = _UNSET, help: str | None = None,
           **kwargs: Any) -> Any:
    """A ``typer.Option`` for field ``name`` of ``params``; ``default`` overrides the field's where the option
    parses text that the command turns into the field's value (a comma-separated list for a tuple, say)."""
    field_of(params, name)  # a typo fails at import, not at run time
    value = params.default(name) if default is _UNSET else default
    if isinstance(value, tuple):
        value = list(value) if value else None
    if value is dataclasses.MISSING:
        value = ...
    names = flag(name)
    if value is True:  # a switch that is on by default: --x/--no-x
        names = f"{names}/--no-{name.replace('_', '-')}"
    return typer.Option(value, names, *aliases, help=help if help is not None else params.doc(name), **kwargs)


def build(params: type[Params], **values: Any) -> Any:
    """``params(**values)`` for the fields named in ``values`` (lists become tuples); the rest keep defaults."""
    names = {f.name for f in dataclasses.fields(params)}
    unknown = set(values) - names
    if unknown:
        raise TypeError(f"{params.__name__} has no parameter(s) {', '.join(sorted(unknown))}")
    return params(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def fit_table(title: str, columns: tuple[str, ...], rows: list[tuple[str, ...]]):
    """A rich table readable at 80 columns (or any width): no outer edge, number columns keep their cells' width
    (their headers wrap at spaces), the first column (names) folds."""
    from rich.table import Table

    table = Table(title=title, show_edge=False)
    for k, col in enumerate(columns):
        width = max([len(r[k]) for r in rows] + [max(len(w) for w in col.split())])
        table.add_column(col, justify="left" if k == 0 else "right", overflow="fold",
                         min_width=None if k == 0 else width)
    for r in rows:
        table.add_row(*r)
    return table


__all__ = ["build", "fit_table", "flag", "option"]
