"""Wheel and non-dominant soil parameters (the paper's Table III), in SI units.

Table III prints k_c in kPa/m^(N-1), k_phi in kPa/m^N, c in kPa and lengths in mm; here everything is
converted to Pa and m once (mixing kPa with N shifts the estimated N by about -1.5).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ctem.errors import CtemError


@dataclass(frozen=True)
class WheelParams:
    """Rigid lugged wheel geometry [m].

    radius: r, rim radius; width: b; lug_height: h; shear_radius: r_s, the equivalent shearing radius
    (rim plus half a lug in Table III: 0.145 m).
    """

    radius: float = 0.14
    width: float = 0.15
    lug_height: float = 0.01
    shear_radius: float = 0.145

    def __post_init__(self) -> None:
        for name in ("radius", "width", "shear_radius"):
            v = getattr(self, name)
            if not (v > 0.0 and v < float("inf")):
                raise CtemError(f"wheel parameters: {name} must be a positive length in metres, got {v!r}")
        if not self.lug_height >= 0.0:
            raise CtemError(f"wheel parameters: lug_height must be >= 0 m, got {self.lug_height!r}")
        if self.shear_radius < self.radius:
            raise CtemError(
                f"wheel parameters: shear_radius {self.shear_radius} m is smaller than the radius {self.radius} m"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SoilParams:
    """Non-dominant soil parameters, fixed at typical values while N and phi are estimated.

    k_c: cohesive modulus [Pa/m^(N-1)]; k_phi: frictional modulus [Pa/m^N]; cohesion: c [Pa];
    shear_modulus: K, the shear deformation modulus [m].
    """

    k_c: float = 100e3
    k_phi: float = 1400e3
    cohesion: float = 1e3
    shear_modulus: float = 0.016

    def __post_init__(self) -> None:
        if not (self.k_c >= 0.0 and self.k_phi >= 0.0 and self.k_c + self.k_phi > 0.0):
            raise CtemError(f"soil parameters: k_c and k_phi must be >= 0 Pa and not both 0, got {self}")
        if not self.cohesion >= 0.0:
            raise CtemError(f"soil parameters: cohesion must be >= 0 Pa, got {self.cohesion!r}")
        if not self.shear_modulus > 0.0:
            raise CtemError(f"soil parameters: shear_modulus K must be > 0 m, got {self.shear_modulus!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


TABLE_III_WHEEL = WheelParams()
TABLE_III_SOIL = SoilParams()
