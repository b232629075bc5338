"""Wheel logs: per driving wheel, the normal force, resistive torque, angular speed and sinkage at 100 Hz.

Layout in a recording (HDF5; see ``ctem.io.recording``), all arrays (M,) float64 unless stated::

    /wheels                   attrs (validated against the ``wheels`` schema): format_version=1,
                              names (W,) wheel names in order (e.g. "left", "right"),
                              contact_points (W, 3) wheel contact points in the body frame [m],
                              wheel_radius, wheel_width, lug_height, shear_radius [m],
                              clock = "mocap" (stamps are on the mocap clock), source (free text)
    /wheels/stamp             seconds, strictly increasing, shared by all wheels
    /wheels/<name>/force_normal   F_N [N]: vertical load measured by the wheel's F/T sensor
    /wheels/<name>/torque         M_R [N m]: driving (resistive) torque about the wheel axle
    /wheels/<name>/omega          wheel angular speed [rad/s] (encoder), positive driving forward
    /wheels/<name>/sinkage        sinkage z [m] (from depth and poses on the real rover)
    /wheels/<name>/truth_N        synthetic data only, optional: the sinkage exponent under the wheel
    /wheels/<name>/truth_phi      ... the internal friction angle [deg]
    /wheels/<name>/truth_class    ... (M,) uint8 class id under the contact point
    /wheels/<name>/truth_slip     ... the true slip ratio
    /wheels/<name>/truth_load     ... the true wheel load [N] (before sensor noise)

Every dataset carries a ``units`` attribute. Body frame: x forward, y left, z up, origin on the ground
midway between the two driving wheels; by default the contact points are (0, +track/2, 0) (left) and
(0, -track/2, 0) (right).

Validation (on write, on read and in the CSV importer): shapes (M,) alike, all values finite, stamps
strictly increasing, at least one sample; an error names the dataset path and the index at fault.
Physically odd but finite values (negative loads, zero omega, a gap between stamps) are kept in the file;
``ctem fit-properties`` skips such samples and reports how many.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.hdf5 import check_local, check_table, write_dataset
from ctem.io.inputs import regular_file
from ctem.io.schema import validate
from ctem.terramech.wheel import WheelParams

SCHEMA = "wheels"
FORMAT_VERSION = 1
DEFAULT_TRACK = 0.50  # m between the driving wheels' contact points (the synthetic rover's)
CHANNELS = ("force_normal", "torque", "omega", "sinkage")
TRUTH = ("truth_N", "truth_phi", "truth_class", "truth_slip", "truth_load")
UNITS = {
    "stamp": "s",
    "force_normal": "N",
    "torque": "N m",
    "omega": "rad/s",
    "sinkage": "m",
    "truth_N": "1",
    "truth_phi": "deg",
    "truth_class": "class id",
    "truth_slip": "1",
    "truth_load": "N",
}


@dataclass
class WheelChannels:
    """One wheel's channels, each (M,): F_N [N], M_R [N m], omega [rad/s], sinkage [m]; ``truth`` optional
    synthetic ground truth keyed by the names of :data:`TRUTH` (same shape)."""

    force_normal: np.ndarray
    torque: np.ndarray
    omega: np.ndarray
    sinkage: np.ndarray
    truth: dict[str, np.ndarray] = field(default_factory=dict)


def default_contact_points(track: float = DEFAULT_TRACK) -> dict[str, np.ndarray]:
    """Body-frame contact points of the two driving wheels: left (0, +track/2, 0), right (0, -track/2, 0)."""
    return {"left": np.array([0.0, track / 2.0, 0.0]), "right": np.array([0.0, -track / 2.0, 0.0])}


@dataclass
class WheelLog:
    """Wheel logs of one trial.

    stamp (M,) float64 s on the mocap clock; wheels: name -> :class:`WheelChannels`; contact_points:
    name -> (3,) body-frame contact point [m]; wheel: the wheels' geometry; source: free text.
    """

    stamp: np.ndarray
    wheels: dict[str, WheelChannels]
    contact_points: dict[str, np.ndarray] = field(default_factory=default_contact_points)
    wheel: WheelParams = field(default_factory=WheelParams)
    source: str = ""

    @property
    def names(self) -> list[str]:
        return list(self.wheels)

    def __len__(self) -> int:
        return int(np.asarray(self.stamp).shape[0])

    @property
    def track(self) -> float:
        """Distance between the first two wheels' contact points [m]."""
        a, b = (np.asarray(self.contact_points[n], np.float64) for n in self.names[:2])
        return float(np.linalg.norm(a - b))

    def attrs(self) -> dict:
        """The ``/wheels`` group attributes as a JSON object (schema ``wheels``)."""
        return {
            "format_version": FORMAT_VERSION,
            "names": list(self.names),
            "contact_points": [np.asarray(self.contact_points[n], np.float64).tolist() for n in self.names],
            "wheel_radius": float(self.wheel.radius),
            "wheel_width": float(self.wheel.width),
            "lug_height": float(self.wheel.lug_height),
            "shear_radius": float(self.wheel.shear_radius),
            "clock": "mocap",
            "source": str(self.source),
        }


# --- validation ------------------------------------------------------------------------------------------
def _check_array(a, path: str, where: str, m: int | None) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 1 or (m is not None and a.shape[0] != m):
        raise CtemError(f"{where}: {path}: expected shape ({m if m is not None else 'M'},), got {a.shape}")
    if not np.issubdtype(a.dtype, np.number):
        raise CtemError(f"{where}: {path}: expected numbers, got dtype {a.dtype}")
    bad = ~np.isfinite(a.astype(np.float64))
    if bad.any():
        i = int(np.argmax(bad))
        raise CtemError(f"{where}: {path}[{i}]: value {a[i]!r} is not finite")
    return a


def validate_log(log: WheelLog, where: str = "wheel log") -> None:
    """Raise CtemError naming ``where``, the dataset path and the index at fault if ``log`` is malformed."""
    stamp = _check_array(log.stamp, "/wheels/stamp", where, None)
    m = stamp.shape[0]
    if m == 0:
        raise CtemError(f"{where}: /wheels/stamp: a wheel log needs at least one sample")
    d = np.diff(stamp.astype(np.float64))
    if (d <= 0).any():
        i = int(np.argmax(d <= 0)) + 1
        raise CtemError(
            f"{where}: /wheels/stamp[{i}]: {stamp[i]!r} s does not follow {stamp[i - 1]!r} s "
            f"(stamps must be strictly increasing)"
        )
    if not log.wheels:
        raise CtemError(f"{where}: /wheels: no wheels")
    for name, ch in log.wheels.items():
        if not name or "/" in name or name == "stamp":
            raise CtemError(f"{where}: /wheels: invalid wheel name {name!r}")
        for c in CHANNELS:
            _check_array(getattr(ch, c), f"/wheels/{name}/{c}", where, m)
        for k, v in ch.truth.items():
            if k not in TRUTH:
                raise CtemError(f"{where}: /wheels/{name}/{k}: unknown truth dataset (known: {', '.join(TRUTH)})")
            _check_array(v, f"/wheels/{name}/{k}", where, m)
        if name not in log.contact_points:
            raise CtemError(f"{where}: /wheels attribute contact_points: no contact point for wheel {name!r}")
        p = np.asarray(log.contact_points[name], np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise CtemError(f"{where}: /wheels attribute contact_points[{name}]: expected 3 finite numbers, got {p}")
    validate(log.attrs(), SCHEMA, f"{where}: /wheels attributes")


# --- HDF5 ------------------------------------------------------------------------------------------------
def write_wheels(h5file: h5py.File | h5py.Group, log: WheelLog) -> None:
    """Write ``log`` to the group ``/wheels`` of an open, writable HDF5 file (it must not exist yet)."""
    where = getattr(h5file, "filename", "wheel log")
    validate_log(log, where)
    if "wheels" in h5file:
        raise CtemError(f"{where}: /wheels already exists")
    g = h5file.create_group("wheels", track_order=True)
    for k, v in log.attrs().items():
        g.attrs[k] = v
    ds = write_dataset(g, "stamp", np.asarray(log.stamp, np.float64))
    ds.attrs["units"] = UNITS["stamp"]
    for name, ch in log.wheels.items():
        w = g.create_group(name, track_order=True)
        for c in CHANNELS:
            d = write_dataset(w, c, np.asarray(getattr(ch, c), np.float64))
            d.attrs["units"] = UNITS[c]
        for k, v in ch.truth.items():
            dtype = np.uint8 if k == "truth_class" else np.float64
            d = write_dataset(w, k, np.asarray(v).astype(dtype))
            d.attrs["units"] = UNITS[k]


def _attr_value(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return [x.decode() if isinstance(x, bytes) else x for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_wheels(h5file: h5py.File | h5py.Group) -> WheelLog | None:
    """Read ``/wheels`` of an open HDF5 file; None if the file has no wheel logs. Validates everything."""
    where = getattr(h5file, "filename", "wheel log")
    g = h5file.get("wheels")
    if g is None:
        return None
    if not isinstance(g, h5py.Group):
        raise CtemError(f"{where}: /wheels is not a group")
    attrs = {k: _attr_value(v) for k, v in g.attrs.items()}
    validate(attrs, SCHEMA, f"{where}: /wheels attributes")
    names = list(attrs["names"])
    cps = np.asarray(attrs["contact_points"], np.float64)
    if cps.shape != (len(names), 3):
        raise CtemError(f"{where}: /wheels attribute contact_points: expected ({len(names)}, 3), got {cps.shape}")

    def dataset(path: str, required: bool = True):
        check_local(g, path, f"{where}: /wheels")  # no link to another file, no external storage
        obj = g.get(path)
        if obj is None:
            if required:
                raise CtemError(f"{where}: missing dataset /wheels/{path}")
            return None
        if not isinstance(obj, h5py.Dataset):
            raise CtemError(f"{where}: /wheels/{path} is not a dataset")
        check_table(obj, f"{where}: /wheels/{path}", (1, 2))  # declared size checked before the read
        try:
            return obj[()]
        except (OSError, RuntimeError) as e:
            raise CtemError(f"{where}: /wheels/{path} cannot be read (corrupt?): {e}") from None

    wheels = {}
    for name in names:
        chans = {c: np.asarray(dataset(f"{name}/{c}"), np.float64) for c in CHANNELS}
        truth = {}
        for k in TRUTH:
            v = dataset(f"{name}/{k}", required=False)
            if v is not None:
                truth[k] = np.asarray(v, np.uint8 if k == "truth_class" else np.float64)
        wheels[name] = WheelChannels(**chans, truth=truth)
    log = WheelLog(
        stamp=np.asarray(dataset("stamp"), np.float64),
        wheels=wheels,
        contact_points={n: cps[i] for i, n in enumerate(names)},
        wheel=WheelParams(
            radius=float(attrs["wheel_radius"]),
            width=float(attrs["wheel_width"]),
            lug_height=float(attrs["lug_height"]),
            shear_radius=float(attrs["shear_radius"]),
        ),
        source=str(attrs.get("source", "")),
    )
    validate_log(log, where)
    return log


# --- CSV -------------------------------------------------------------------------------------------------
def read_wheels_csv(
    path: Path | str,
    contact_points: dict[str, np.ndarray] | None = None,
    track: float = DEFAULT_TRACK,
    wheel: WheelParams | None = None,
) -> WheelLog:
    """Import wheel logs from a CSV file (comma separated, ``#`` comment lines, one header line).

    Columns: ``stamp`` [s] and, per wheel, ``<wheel>_force_normal`` [N], ``<wheel>_torque`` [N m],
    ``<wheel>_omega`` [rad/s], ``<wheel>_sinkage`` [m]; optional ``<wheel>_truth_N`` etc. (see :data:`TRUTH`).
    Wheels appear in the order of their first column. Contact points default to
    :func:`default_contact_points` (``track``) for wheels named left and right; other names need
    ``contact_points``. Errors name the file, line and column.
    """
    path = Path(path)
    regular_file(path, "wheel log CSV")  # a named pipe is refused, never opened
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise CtemError(f"{path}: file not found") from None
    except UnicodeDecodeError:
        raise CtemError(f"{path}: not a text CSV file") from None
    lines = [
        (i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise CtemError(f"{path}: empty CSV (no header)")
    header_line, header = lines[0]
    cols = [c.strip() for c in next(csv.reader([header]))]
    if "stamp" not in cols:
        raise CtemError(f"{path}: line {header_line}: no 'stamp' column (columns: {', '.join(cols)})")
    if len(set(cols)) != len(cols):
        raise CtemError(f"{path}: line {header_line}: duplicate column names")
    fields = CHANNELS + TRUTH
    layout: dict[str, dict[str, int]] = {}
    for j, c in enumerate(cols):
        if c == "stamp":
            continue
        for f in sorted(fields, key=len, reverse=True):
            if c.endswith("_" + f) and len(c) > len(f) + 1:
                layout.setdefault(c[: -len(f) - 1], {})[f] = j
                break
        else:
            raise CtemError(
                f"{path}: line {header_line}: column {c!r} is not 'stamp' or '<wheel>_<field>' "
                f"with field one of {', '.join(fields)}"
            )
    if not layout:
        raise CtemError(f"{path}: line {header_line}: no wheel columns")
    for name, fs in layout.items():
        missing = [f for f in CHANNELS if f not in fs]
        if missing:
            raise CtemError(f"{path}: wheel {name!r} lacks column(s) {', '.join(name + '_' + f for f in missing)}")
    rows = []
    for lineno, line in lines[1:]:
        cells = next(csv.reader([line]))
        if len(cells) != len(cols):
            raise CtemError(f"{path}: line {lineno}: {len(cells)} values for {len(cols)} columns")
        row = []
        for j, cell in enumerate(cells):
            try:
                row.append(float(cell))
            except ValueError:
                raise CtemError(
                    f"{path}: line {lineno}, column {cols[j]!r}: {cell.strip()!r} is not a number"
                ) from None
        rows.append(row)
    data = np.asarray(rows, np.float64).reshape(len(rows), len(cols))
    line_of = [ln for ln, _ in lines[1:]]
    for j, c in enumerate(cols):
        bad = ~np.isfinite(data[:, j])
        if bad.any():
            raise CtemError(f"{path}: line {line_of[int(np.argmax(bad))]}, column {c!r}: value is not finite")
    stamp = data[:, cols.index("stamp")]
    d = np.diff(stamp)
    if (d <= 0).any():
        i = int(np.argmax(d <= 0)) + 1
        raise CtemError(f"{path}: line {line_of[i]}, column 'stamp': {stamp[i]!r} does not follow {stamp[i - 1]!r}")
    wheels = {}
    for name, fs in layout.items():
        truth = {f: data[:, j] for f, j in fs.items() if f in TRUTH}
        if "truth_class" in truth:
            truth["truth_class"] = truth["truth_class"].astype(np.uint8)
        wheels[name] = WheelChannels(*(data[:, fs[f]] for f in CHANNELS), truth=truth)
    cps = dict(contact_points) if contact_points is not None else {}
    defaults = default_contact_points(track)
    for name in wheels:
        if name not in cps:
            if name not in defaults:
                raise CtemError(f"{path}: wheel {name!r} needs a contact point (only left and right have defaults)")
            cps[name] = defaults[name]
    log = WheelLog(stamp, wheels, cps, wheel or WheelParams(), source=f"csv:{path.name}")
    validate_log(log, str(path))
    return log


def write_wheels_csv(path: Path | str, log: WheelLog) -> None:
    """Write ``log`` as a CSV that :func:`read_wheels_csv` reads back (geometry is not stored in CSV)."""
    validate_log(log, str(path))
    cols = ["stamp"]
    arrays = [np.asarray(log.stamp, np.float64)]
    for name, ch in log.wheels.items():
        for c in CHANNELS:
            cols.append(f"{name}_{c}")
            arrays.append(np.asarray(getattr(ch, c), np.float64))
        for k, v in ch.truth.items():
            cols.append(f"{name}_{k}")
            arrays.append(np.asarray(v, np.float64))
    out = [",".join(cols)]
    for row in np.stack(arrays, 1):
        out.append(",".join(repr(float(x)) for x in row))
    write_bytes(path, ("\n".join(out) + "\n").encode())
