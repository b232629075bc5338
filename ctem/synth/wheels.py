"""Synthetic wheel logs: what the rover's F/T sensors and encoders would record driving the synthetic path.

For each driving wheel (contact points (0, +-track/2, 0) in the body frame, moved by the body pose):

1. terrain: the class under the contact point (``yard.class_at``) and its patch (``yard.patch_at``); each
   (patch, class) pair gets one draw of (N, phi) from the class's Gaussian in the class map (Table VI by
   default), truncated to N in [0.05, 2.0] and phi in [5, 75] deg by redrawing.
2. load: the rover's weight on the driving wheels, shared by a side slope (roll) and shaken by a smooth
   vibration of a few percent.
3. slip, a simple drive model: the wheel must push the resistance R = W (f_r + sin grade) + m a / 2
   (rolling resistance f_r = tan(theta1/2) / 2 from sinkage, grade from the body pitch, the acceleration
   along the body x axis) with a thrust capacity H = W tan phi + c b L over the shear length
   L = r_s theta1'; Janosi-Hanamoto's shear curve 1 - exp(-s L / K) = R / H gives the slip, plus a base
   slip and a smooth vibration, clipped to [0, 0.6].
4. sinkage: the forward model (``ctem.terramech.solve_sinkage``) at that load and slip. After a terrain
   change the wheel straddles both terrains and settles: the (N, phi) it feels follow those under the
   contact point with a first-order lag over ``settle_distance`` metres of travel, so that samples at
   junctions give estimates between the two terrains' (as the paper observes on the real rover).
5. the measured channels: F_N = load, M_R = the forward model's torque at the actual sinkage plus the wheel's
   inertia times its angular acceleration, omega = v / (r_s (1 - s)) from the contact point's forward speed,
   each with Gaussian sensor noise.

The truth (N, phi, class, slip, load) is recorded per sample as the optional ``truth_*`` datasets.

On the synthetic yard the contact points meet soil, stony soil, gravel and bedrock only: the rover's path keeps
0.6 m inside the yard however long it drives (:meth:`ctem.synth.path.RoverPath.random`), and rocks keep clear of
it (:class:`ctem.synth.yard.Yard`). Bedrock is drivable and gets its own class's draw (N about 0.1: the
forward model sinks micrometres). A class without physical properties under a wheel (background, from another
yard or path) stays an error rather than a made-up terrain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.wheels import WheelChannels, WheelLog, default_contact_points
from ctem.synth.path import TRACK
from ctem.terramech.model import forward, solve_sinkage
from ctem.terramech.wheel import SoilParams, WheelParams

G = 9.81
N_RANGE = (0.05, 2.0)
PHI_RANGE = (5.0, 75.0)  # deg


@dataclass(frozen=True)
class RoverDynamics:
    """The synthetic rover's mass properties and drive behaviour."""

    mass: float = 33.0  # kg
    driven_share: float = 2.0 / 3.0  # of the weight, on the two driving wheels together (the rest: follower)
    cg_height: float = 0.30  # m above the ground
    wheel_inertia: float = 0.05  # kg m^2, wheel and motor reflected to the axle
    settle_distance: float = 0.03  # m of travel to settle to a new sinkage
    base_slip: float = 0.02
    slip_vibration: float = 0.015  # std of the smooth slip fluctuation
    load_vibration: float = 0.03  # relative std of the smooth load fluctuation
    vibration_time: float = 0.05  # s, correlation time of the vibrations


@dataclass(frozen=True)
class WheelNoise:
    """Standard deviations of the sensor noise."""

    force_normal: float = 1.0  # N
    torque: float = 0.02  # N m
    omega: float = 0.005  # rad/s
    sinkage: float = 0.0003  # m


def _gaussian(props: dict | None, key: str, cls: str) -> tuple[float, float]:
    try:
        g = props[key]  # type: ignore[index]
        return float(g["mu"]), float(g["sigma"])
    except (TypeError, KeyError):
        raise CtemError(f"class map: class {cls!r} has no {key} distribution in its properties") from None


def patch_properties(
    classes: ClassMap, seed: int, patches: np.ndarray, class_ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One (N, phi [deg]) draw per (patch, class) pair, (n,) each, from the class's distribution.

    Deterministic: the draw of a pair depends only on ``seed``, the patch and the class, not on which other
    pairs are asked for. A class whose mean N or phi is not positive (background) is a CtemError.
    """
    patches = np.asarray(patches, np.int64)
    class_ids = np.asarray(class_ids, np.int64)
    by_id = {c.id: c for c in classes.classes}
    N = np.zeros(patches.shape)
    phi = np.zeros(patches.shape)
    for i, (p, k) in enumerate(zip(patches.tolist(), class_ids.tolist(), strict=True)):
        info = by_id.get(k)
        if info is None:
            raise CtemError(f"class id {k} under the wheel is not in the class map")
        n_mu, n_sd = _gaussian(info.properties, "N", info.name)
        p_mu, p_sd = _gaussian(info.properties, "phi", info.name)
        if not (n_mu > 0 and p_mu > 0):
            raise CtemError(
                f"class {info.name!r} has no physical terrain properties (N mu {n_mu}, phi mu {p_mu}): "
                f"a wheel cannot drive on it"
            )
        rng = np.random.default_rng([int(seed), p + 1, k])
        N[i] = _truncated(rng, n_mu, n_sd, N_RANGE)
        phi[i] = _truncated(rng, p_mu, p_sd, PHI_RANGE)
    return N, phi


def _truncated(rng: np.random.Generator, mu: float, sd: float, bounds: tuple[float, float]) -> float:
    for _ in range(64):
        x = rng.normal(mu, sd)
        if bounds[0] <= x <= bounds[1]:
            return float(x)
    return float(np.clip(mu, *bounds))


def _smooth(rng: np.random.Generator, n: int, samples: float) -> np.ndarray:
    x = gaussian_filter1d(rng.standard_normal(n + 8 * int(samples + 1)), max(samples, 1e-3), mode="wrap")
    x = x[: n]
    sd = float(x.std()) or 1.0
    return (x - x.mean()) / sd


def _lag(x: np.ndarray, decay: np.ndarray) -> np.ndarray:
    """First-order lag: y[0] = x[0], y[i] = x[i] + (y[i-1] - x[i]) decay[i]."""
    y = np.empty_like(x)
    y[0] = x[0]
    for i in range(1, x.size):
        y[i] = x[i] + (y[i - 1] - x[i]) * decay[i]
    return y


def simulate_wheels(
    yard,
    path,
    classes: ClassMap,
    rng: np.random.Generator,
    rate: float = 100.0,
    *,
    t0: float | None = None,
    t1: float | None = None,
    track: float | None = None,
    wheel: WheelParams | None = None,
    soil: SoilParams | None = None,
    rover: RoverDynamics | None = None,
    noise: WheelNoise | None = None,
) -> WheelLog:
    """Wheel logs of the two driving wheels along ``path`` through ``yard``, at ``rate`` Hz on the path's clock.

    yard: ``class_at(xy (n, 2)) -> (n,)``, ``patch_at(xy) -> (n,)``; path: ``pose(t (n,)) -> (n, 4, 4)``
    T_world_body, ``t_start``, ``t_end``. Samples cover [t0, t1] (default: the whole path). ``track``
    defaults to the synthetic rover's (``ctem.synth.path.TRACK``). Returns a :class:`WheelLog` with
    truth datasets. Same rng state, same log.
    """
    w = wheel or WheelParams()
    p = soil or SoilParams()
    dyn = rover or RoverDynamics()
    nz = noise or WheelNoise()
    if track is None:
        track = TRACK
    t0 = float(path.t_start) if t0 is None else float(t0)
    t1 = float(path.t_end) if t1 is None else float(t1)
    if not (rate > 0 and t1 > t0):
        raise CtemError(f"simulate_wheels: need rate > 0 and t1 > t0, got rate {rate}, [{t0}, {t1}]")
    m = int(np.floor((t1 - t0) * rate + 1e-9)) + 1
    if m < 3:
        raise CtemError(f"simulate_wheels: [{t0}, {t1}] s at {rate} Hz gives fewer than 3 samples")
    t = t0 + np.arange(m) / rate
    T = path.pose(t)
    R, trans = T[:, :3, :3], T[:, :3, 3]
    fwd = R[:, :, 0]
    sin_grade = fwd[:, 2]
    roll_z = R[:, 2, 1]  # body y axis' height component: > 0 with the left side up
    tilt = np.clip(R[:, 2, 2], 0.0, 1.0)
    body_v = np.einsum("ij,ij->i", np.gradient(trans, t, axis=0), fwd)
    body_a = np.gradient(body_v, t)
    contacts = default_contact_points(track)
    seed = int(rng.integers(2**62))
    w_total = dyn.mass * G * dyn.driven_share * tilt

    wheels: dict[str, WheelChannels] = {}
    for name, side in (("left", 1.0), ("right", -1.0)):
        pts = trans + np.einsum("nij,j->ni", R, contacts[name])
        xy = pts[:, :2]
        cls = np.asarray(yard.class_at(xy)).astype(np.int64)
        patch = np.asarray(yard.patch_at(xy)).astype(np.int64)
        pairs, inverse = np.unique(np.stack([patch, cls], 1), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        try:
            pN, pphi = patch_properties(classes, seed, pairs[:, 0], pairs[:, 1])
        except CtemError as e:
            # name the first sample on the offending class
            raise CtemError(f"simulate_wheels: wheel {name!r} from t = {t[0]:.2f} s: {e}") from None
        N, phi = pN[inverse], pphi[inverse]
        v = np.einsum("ij,ij->i", np.gradient(pts, t, axis=0), fwd)  # contact point speed along the heading
        share = 0.5 * (1.0 - side * 2.0 * dyn.cg_height * roll_z / track)
        load = w_total * np.clip(share, 0.05, 0.95)
        load = load * (1.0 + dyn.load_vibration * _smooth(rng, m, dyn.vibration_time * rate))
        load = np.maximum(load, 1.0)
        vib = dyn.slip_vibration * _smooth(rng, m, dyn.vibration_time * rate)

        # at a terrain change the wheel straddles both terrains, then settles: the terrain it feels follows
        # the one under its contact point with a first-order lag over ``settle_distance`` metres of travel
        step = np.concatenate([[0.0], np.abs(v[1:]) / rate])  # m travelled since the previous sample
        decay = np.exp(-step / dyn.settle_distance)
        N_eff, phi_eff = _lag(N, decay), _lag(phi, decay)
        s = np.full(m, dyn.base_slip)
        for _ in range(2):  # sinkage and slip depend weakly on each other: two fixed-point rounds
            z = solve_sinkage(load, N_eff, phi_eff, s, w, p)
            theta1 = np.arccos(1.0 - z / w.radius)
            theta1p = np.arccos((w.radius - z) / w.shear_radius)
            shear_len = w.shear_radius * theta1p
            resist = load * (0.5 * np.tan(theta1 / 2.0) + sin_grade) + 0.5 * dyn.mass * body_a
            thrust = load * np.tan(np.radians(phi_eff)) + p.cohesion * w.width * shear_len
            rho = np.clip(resist / thrust, 0.0, 0.95)
            s = np.clip(dyn.base_slip - p.shear_modulus * np.log1p(-rho) / shear_len + vib, 0.0, 0.6)
        z = solve_sinkage(load, N_eff, phi_eff, s, w, p)
        _, torque = forward(N_eff, phi_eff, s, z, w, p)
        omega = v / (w.shear_radius * (1.0 - s))
        torque = np.sign(v) * torque + dyn.wheel_inertia * np.gradient(omega, t)
        wheels[name] = WheelChannels(
            force_normal=load + rng.normal(0.0, nz.force_normal, m),
            torque=torque + rng.normal(0.0, nz.torque, m),
            omega=omega + rng.normal(0.0, nz.omega, m),
            sinkage=z + rng.normal(0.0, nz.sinkage, m),
            truth={
                "truth_N": N,
                "truth_phi": phi,
                "truth_class": cls.astype(np.uint8),
                "truth_slip": s,
                "truth_load": load,
            },
        )
    return WheelLog(t, wheels, contacts, w, source=f"ctem synth wheels (seed {seed})")
