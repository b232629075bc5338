"""Model registry.

Each model lives in its own module of this package and registers a builder with :func:`register`::

    @register("dabnet-lite")
    def _build(num_classes: int, **options) -> nn.Module: ...

Python API: :func:`names` lists the registered models, :func:`build` makes one.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import torch.nn as nn

from ctem.errors import CtemError

Builder = Callable[..., nn.Module]
_REGISTRY: dict[str, Builder] = {}

# One module per model file; importing it registers its builders. Add new model modules here.
_MODULES: tuple[str, ...] = (
    "dabnet", "enet", "esnet", "lednet", "edanet", "contextnet", "fast_scnn", "cgnet", "espnetv2",
)


def register(name: str) -> Callable[[Builder], Builder]:
    """Decorator: register ``builder(num_classes, **options) -> nn.Module`` under ``name``."""

    def deco(builder: Builder) -> Builder:
        if name in _REGISTRY:
            raise ValueError(f"model {name!r} registered twice")
        _REGISTRY[name] = builder
        return builder

    return deco


def _load_all() -> None:
    for mod in _MODULES:
        importlib.import_module(f"{__name__}.{mod}")


def names() -> list[str]:
    """Registered model names in the order of ``_MODULES`` (then of their module), whichever module was imported
    first: the listing does not depend on import order."""
    _load_all()
    rank = {f"{__name__}.{m}": i for i, m in enumerate(_MODULES)}
    return sorted(_REGISTRY, key=lambda n: rank.get(_REGISTRY[n].__module__, len(rank)))


def check_names(models: tuple[str, ...] | list[str]) -> None:
    """Unknown model names are a CtemError listing the known ones."""
    known = names()
    bad = [m for m in models if m not in known]
    if bad:
        raise CtemError(f"unknown model(s) {', '.join(bad)}; known models: {', '.join(known)}")


def build(name: str, num_classes: int, **options) -> nn.Module:
    """Build model ``name`` for ``num_classes`` classes; unknown names are a CtemError listing the known ones."""
    _load_all()
    try:
        builder = _REGISTRY[name]
    except KeyError:
        raise CtemError(f"unknown model {name!r}; known models: {', '.join(names())}") from None
    if num_classes < 1:
        raise CtemError(f"num_classes must be positive, got {num_classes}")
    return builder(num_classes, **options)
