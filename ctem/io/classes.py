"""The class map (``classes.json``): class ids, names, display colours and optional property priors.

Every command reads the class map of its collection or dataset; nothing takes classes from a constant.
:func:`default_ctem` is only what ``ctem synth`` and importers write into a *new* collection.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.schema import read_json, write_json

SCHEMA = "classes"
PROPERTY_RANGES = {"N": (0.0, 10.0), "phi": (0.0, 90.0)}
"""Accepted range of a class's property prior (mu and sigma): sinkage exponent N (dimensionless), internal
friction angle phi (degrees)."""


@dataclass(frozen=True)
class ClassInfo:
    id: int
    name: str
    color: tuple[int, int, int]
    properties: dict[str, Any] | None = None


@dataclass(frozen=True)
class ClassMap:
    classes: tuple[ClassInfo, ...]
    ignore_index: int = 255
    name: str = ""
    _by_name: dict[str, ClassInfo] = field(default=None, repr=False, compare=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        ids = [c.id for c in self.classes]
        if len(set(ids)) != len(ids):
            raise CtemError(f"class map: duplicate class ids {ids}")
        if self.ignore_index in ids:
            raise CtemError(f"class map: ignore_index {self.ignore_index} is also a class id")
        names = [c.name for c in self.classes]
        if len(set(names)) != len(names):
            raise CtemError(f"class map: duplicate class names {names}")
        object.__setattr__(self, "_by_name", {c.name: c for c in self.classes})

    # --- queries -------------------------------------------------------------------------------
    @property
    def ids(self) -> list[int]:
        return [c.id for c in self.classes]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.classes]

    @property
    def num_classes(self) -> int:
        """Number of classes; ids are expected to be 0..num_classes-1 for training."""
        return len(self.classes)

    def id_of(self, name: str) -> int:
        try:
            return self._by_name[name].id
        except KeyError:
            raise CtemError(f"class map has no class named {name!r} (has {', '.join(self.names)})") from None

    def colors(self) -> np.ndarray:
        """(256, 3) uint8 palette: class id -> colour, ignore and unused ids black."""
        pal = np.zeros((256, 3), np.uint8)
        for c in self.classes:
            pal[c.id] = c.color
        return pal

    def colorize(self, label: np.ndarray) -> np.ndarray:
        """(H, W) uint8 label map -> (H, W, 3) uint8 RGB picture."""
        return self.colors()[label]

    def valid_values(self) -> np.ndarray:
        """(256,) bool: which uint8 values a label map may contain (class ids and ignore)."""
        ok = np.zeros(256, bool)
        ok[self.ids] = True
        ok[self.ignore_index] = True
        return ok

    def check_labels(self, label: np.ndarray, where: str) -> None:
        """Raise CtemError naming ``where`` if ``label`` holds a value outside the class map."""
        label = np.asarray(label)
        if label.dtype == np.uint8:
            # a histogram of the values is ~10x faster than np.unique on a full frame (every label read)
            bad = np.flatnonzero((np.bincount(label.ravel(), minlength=256) > 0) & ~self.valid_values())
        else:
            present = np.unique(label)
            inside = (present >= 0) & (present < 256)
            ok = np.zeros(present.shape, bool)
            ok[inside] = self.valid_values()[present[inside].astype(int)]
            bad = present[~ok]
        if bad.size:
            raise CtemError(
                f"{where}: label values {bad.tolist()} are not in the class map "
                f"(ids {self.ids}, ignore {self.ignore_index})"
            )

    # --- files ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"version": 1}
        if self.name:
            out["name"] = self.name
        out["ignore_index"] = self.ignore_index
        items = []
        for c in self.classes:
            item: dict[str, Any] = {"id": c.id, "name": c.name, "color": list(c.color)}
            if c.properties is not None:
                item["properties"] = c.properties
            items.append(item)
        out["classes"] = items
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> ClassMap:
        return cls(
            classes=tuple(
                ClassInfo(int(c["id"]), c["name"], tuple(c["color"]), c.get("properties"))  # type: ignore[arg-type]
                for c in obj["classes"]
            ),
            ignore_index=int(obj["ignore_index"]),
            name=obj.get("name", ""),
        )

    def save(self, path: Path | str) -> None:
        write_json(path, self.to_json(), SCHEMA)

    @classmethod
    def load(cls, path: Path | str) -> ClassMap:
        """The class map of the file ``path`` (schema ``classes``); errors name the file."""
        data = read_json(path, SCHEMA)  # a regular file; NaN, Infinity and 1e400 refused there
        for i, c in enumerate(data["classes"]):
            for prop, (lo, hi) in PROPERTY_RANGES.items():
                for stat_ in ("mu", "sigma"):
                    v = (c.get("properties") or {}).get(prop, {}).get(stat_)
                    if v is not None and not lo <= v <= hi:
                        raise CtemError(f"{path}: field classes/{i}/properties/{prop}/{stat_}: {v} is out of "
                                        f"range [{lo}, {hi}]")
        try:
            return cls.from_json(data)
        except CtemError as e:
            raise CtemError(f"{path}: {str(e).removeprefix('class map: ')}") from None


def _props(n_mu: float, n_sigma: float, phi_mu: float, phi_sigma: float, drivable: bool) -> dict[str, Any]:
    return {
        "N": {"mu": n_mu, "sigma": n_sigma},
        "phi": {"mu": phi_mu, "sigma": phi_sigma},
        "drivable": drivable,
    }


def default_ctem() -> ClassMap:
    """The CTEM default class map, with the paper's Table VI property distributions as priors."""
    return ClassMap(
        name="ctem",
        ignore_index=255,
        classes=(
            ClassInfo(0, "soil", (222, 184, 115), _props(1.36, 0.25, 29.6, 8.9, True)),
            ClassInfo(1, "stony soil", (170, 110, 60), _props(1.28, 0.32, 36.9, 8.6, True)),
            ClassInfo(2, "gravel", (130, 130, 150), _props(0.92, 0.27, 36.5, 12.4, True)),
            ClassInfo(3, "bedrock", (90, 60, 120), _props(0.10, 0.01, 47.3, 18.7, True)),
            ClassInfo(4, "rock", (220, 40, 40), _props(0.10, 0.01, 47.3, 18.7, False)),
            ClassInfo(5, "background", (40, 160, 200), _props(0.0, 0.0, 0.0, 0.0, False)),
        ),
    )
