"""``properties.json``: the per-class Gaussian distributions of N and phi that turn class probabilities into
property maps (schema ``properties``).

Each class of the class map has an entry: ``source`` "fit" (maximum-likelihood fit of in-situ estimates,
``samples`` of them) or "class map" (the class map's prior, e.g. Table VI, for classes that cannot be
driven on or have too few samples; ``note`` says why).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassInfo, ClassMap
from ctem.io.schema import read_json, write_json

SCHEMA = "properties"


@dataclass(frozen=True)
class ClassProperties:
    id: int
    name: str
    drivable: bool
    source: str  #: "fit" or "class map"
    samples: int
    N_mu: float
    N_sigma: float
    phi_mu: float  #: deg
    phi_sigma: float  #: deg
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        out = {
            "id": self.id,
            "name": self.name,
            "drivable": self.drivable,
            "source": self.source,
            "samples": self.samples,
            "N": {"mu": self.N_mu, "sigma": self.N_sigma},
            "phi": {"mu": self.phi_mu, "sigma": self.phi_sigma},
        }
        if self.note:
            out["note"] = self.note
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ClassProperties:
        return cls(
            id=int(d["id"]),
            name=d["name"],
            drivable=bool(d["drivable"]),
            source=d["source"],
            samples=int(d["samples"]),
            N_mu=float(d["N"]["mu"]),
            N_sigma=float(d["N"]["sigma"]),
            phi_mu=float(d["phi"]["mu"]),
            phi_sigma=float(d["phi"]["sigma"]),
            note=d.get("note", ""),
        )


@dataclass(frozen=True)
class PropertyTable:
    """Per-class distributions and what produced them (``meta``: the rest of properties.json)."""

    classes: tuple[ClassProperties, ...]
    meta: dict[str, Any] = field(default_factory=dict)
    path: str = ""

    def by_name(self) -> dict[str, ClassProperties]:
        return {c.name: c for c in self.classes}

    def arrays(self, classmap: ClassMap, where: str = "") -> dict[str, np.ndarray]:
        """{"N_mu", "N_sigma", "phi_mu", "phi_sigma"} -> (K,) in the order of the network's output channels
        (class ids 0..K-1 of ``classmap``). Every class of ``classmap`` must be in the table, by id and name."""
        where = where or self.path or "properties"
        if sorted(classmap.ids) != list(range(classmap.num_classes)):
            raise CtemError(f"{where}: class ids must be 0..K-1 to match network channels, got {classmap.ids}")
        by_id = {c.id: c for c in self.classes}
        out = {k: np.zeros(classmap.num_classes) for k in ("N_mu", "N_sigma", "phi_mu", "phi_sigma")}
        for info in classmap.classes:
            c = by_id.get(info.id)
            if c is None:
                raise CtemError(f"{where}: class {info.name!r} (id {info.id}) of the class map is missing")
            if c.name != info.name:
                raise CtemError(
                    f"{where}: class id {info.id} is {c.name!r} here but {info.name!r} in the class map "
                    f"(properties fitted for another class map?)"
                )
            for k in out:
                out[k][info.id] = getattr(c, k)
        return out

    def to_json(self) -> dict[str, Any]:
        return {"version": 1, **self.meta, "classes": [c.to_json() for c in self.classes]}


def save_properties(path: Path | str, table: PropertyTable) -> None:
    write_json(path, table.to_json(), SCHEMA)


def load_properties(path: Path | str, classmap: ClassMap | None = None) -> PropertyTable:
    """Read and validate ``properties.json``; with ``classmap``, check that it covers every class."""
    obj = read_json(path, SCHEMA)
    ids = [c["id"] for c in obj["classes"]]
    if len(set(ids)) != len(ids):
        raise CtemError(f"{path}: duplicate class ids {ids}")
    meta = {k: v for k, v in obj.items() if k not in ("version", "classes")}
    table = PropertyTable(tuple(ClassProperties.from_json(c) for c in obj["classes"]), meta, str(path))
    if classmap is not None:
        table.arrays(classmap, str(path))
    return table


def class_map_prior(info: ClassInfo, note: str) -> ClassProperties:
    """The row of class ``info`` from the class map's own properties (Table VI for the CTEM default), for a class
    that cannot be fitted; ``note`` says why."""
    if info.properties is None:
        raise CtemError(f"class map: class {info.name!r} has no properties to fall back on ({note})")
    p = info.properties
    return ClassProperties(
        info.id, info.name, bool(p["drivable"]), "class map", 0, float(p["N"]["mu"]), float(p["N"]["sigma"]),
        float(p["phi"]["mu"]), float(p["phi"]["sigma"]), note,
    )
