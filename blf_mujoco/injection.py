"""What a scenario injects into the loop: torque disturbances, sensor imperfections, actuation
delay, and model error between the controller's nominal model and the plant.

All of it is declared in the scenario and drawn from the run's one ``numpy.random.Generator``
(``scenario.seed``), in a fixed order (initial state, plant parameters, disturbances, sensor
noise), so that the same scenario and seed give the same run. Random sequences are drawn once
before the run into (steps, n) arrays that both engines read row by row.

Sign and units: a disturbance is a generalised force added to the plant (MuJoCo's
``qfrc_applied``, N m), outside the motors' ctrlrange; it is not part of f (the ground truth f is
the plant's own dynamics). Coulomb friction (``frictionloss``) acts through MuJoCo's constraint
solver and is likewise not in f: both are what the controller must reject, not learn.
"""

from __future__ import annotations

import copy
from typing import Annotated, Literal

import mujoco
import numpy as np
from pydantic import Field, model_validator

from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import (
    NonNegativeFloat,
    NonNegPerJoint,
    PerJoint,
    PositiveFloat,
    StrictModel,
    register_kind_tags,
)


# --------------------------------------------------------------------------------------- schemas
class _Dist(StrictModel):
    amplitude: PerJoint  # N m (white: standard deviation)
    joints: list[int] | None = None  # joint indices it acts on (0-based); None: every joint
    t_on: NonNegativeFloat = 0.0  # s
    t_off: float | None = None  # s; None: until the end


class WhiteDist(_Dist):
    kind: Literal["white"]
    bandwidth: PositiveFloat | None = None  # Hz; None: a new sample every control period


class StepDist(_Dist):
    kind: Literal["step"]


class ImpulseDist(_Dist):
    kind: Literal["impulse"]
    duration: PositiveFloat = 0.01  # s, a rectangular pulse of this length at t_on


class PeriodicDist(_Dist):
    kind: Literal["periodic"]
    frequency: PositiveFloat  # Hz
    phase: PerJoint = 0.0  # rad


Disturbance = Annotated[WhiteDist | StepDist | ImpulseDist | PeriodicDist, Field(discriminator="kind")]
register_kind_tags("white", "step", "impulse", "periodic")


class SensorCfg(StrictModel):
    """What the controller measures: q_m = Q(q + n_q), q'_m = Q(q' + n_qd), Q a quantiser."""

    q_noise: NonNegPerJoint = 0.0  # rad, standard deviation of white noise on q
    qd_noise: NonNegPerJoint = 0.0  # rad/s, on q'
    q_quantum: NonNegPerJoint = 0.0  # rad, quantisation step of q (an encoder's resolution); 0: none
    qd_quantum: NonNegPerJoint = 0.0  # rad/s, of q'; 0: none
    actuation_delay: int = Field(default=0, ge=0)  # control periods between computing and applying tau


class PayloadCfg(StrictModel):
    mass: NonNegativeFloat = 0.0  # kg, a point-like mass (solid sphere of `radius`) on the last link
    radius: PositiveFloat = 0.03  # m
    offset: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    body: str | None = None  # body it is attached to; None: the last body of the chain
    t_on: NonNegativeFloat = 0.0  # s: the payload is picked up at t_on (0: there from the start)
    t_off: float | None = None  # s: and dropped at t_off

    @model_validator(mode="after")
    def _order(self):
        if self.t_off is not None and self.t_off <= self.t_on:
            raise ValueError(f"t_off = {self.t_off} must be after t_on = {self.t_on}")
        return self


class PlantRandomCfg(StrictModel):
    """Uniform draws, one per run, from the run's generator (after the initial state)."""

    mass_scale: list[float] | None = Field(default=None, min_length=2, max_length=2)  # [low, high]
    damping_add: list[float] | None = Field(default=None, min_length=2, max_length=2)  # N m s/rad
    payload_mass: list[float] | None = Field(default=None, min_length=2, max_length=2)  # kg


class PlantCfg(StrictModel):
    """Model error on the plant side: the nominal model (``[nominal]``) is not changed by these."""

    mass_scale: PositiveFloat = 1.0  # every body's mass and inertia x this
    damping_add: NonNegPerJoint = 0.0  # N m s/rad added to each joint's damping
    frictionloss: NonNegPerJoint = 0.0  # N m, Coulomb friction of each joint
    payload: PayloadCfg = PayloadCfg()
    random: PlantRandomCfg = PlantRandomCfg()


# --------------------------------------------------------------------------------- plant spec
def _check_range(key: str, r: list[float] | None, low_bound: float = 0.0) -> None:
    if r is not None and not (low_bound <= r[0] <= r[1]):
        raise ConfigValueError(key, f"expected [low, high] with {low_bound} <= low <= high, got {r}")


def draw_plant(cfg: PlantCfg, n: int, rng: np.random.Generator) -> dict:
    """The plant parameters of this run: cfg values, with the [plant.random] draws applied."""
    rnd = cfg.random
    _check_range("plant.random.mass_scale", rnd.mass_scale, 1e-9)
    _check_range("plant.random.damping_add", rnd.damping_add)
    _check_range("plant.random.payload_mass", rnd.payload_mass)
    out = {
        "mass_scale": cfg.mass_scale,
        "damping_add": np.broadcast_to(np.asarray(cfg.damping_add, float), (n,)).copy(),
        "frictionloss": np.broadcast_to(np.asarray(cfg.frictionloss, float), (n,)).copy(),
        "payload_mass": cfg.payload.mass,
    }
    if rnd.mass_scale is not None:
        out["mass_scale"] = cfg.mass_scale * float(rng.uniform(*rnd.mass_scale))
    if rnd.damping_add is not None:
        out["damping_add"] = out["damping_add"] + rng.uniform(*rnd.damping_add, size=n)
    if rnd.payload_mass is not None:
        out["payload_mass"] = cfg.payload.mass + float(rng.uniform(*rnd.payload_mass))
    return out


PAYLOAD_BODY = "blf_payload"


def apply_plant_error(spec: mujoco.MjSpec, cfg: PlantCfg, drawn: dict) -> None:
    """Scale masses, add damping and friction loss, and attach the payload body (massless until
    t_on) to the plant's spec."""
    from blf_mujoco.arms import scale_masses

    if drawn["mass_scale"] != 1.0:
        scale_masses(spec, drawn["mass_scale"])
    joints = list(spec.joints)
    for j, d_add, fl in zip(joints, drawn["damping_add"], drawn["frictionloss"]):
        damping = np.array(j.damping, dtype=float).ravel()
        damping[0] += d_add
        j.damping = damping.tolist()
        j.frictionloss = float(fl)
    p = cfg.payload
    if drawn["payload_mass"] > 0 or cfg.random.payload_mass is not None:
        bodies = [b for b in spec.bodies if b.name != "world"]
        if p.body is None:
            parent = bodies[-1]
        else:
            matches = [b for b in bodies if b.name == p.body]
            if not matches:
                raise ConfigValueError("plant.payload.body", f"no body named {p.body!r}; bodies: "
                                       f"{', '.join(b.name for b in bodies)}")
            parent = matches[0]
        child = parent.add_body()
        child.name = PAYLOAD_BODY
        child.pos = list(p.offset)
        child.mass = drawn["payload_mass"] if p.t_on == 0 else 0.0
        inertia = 0.4 * child.mass * p.radius**2
        child.inertia = [inertia] * 3
        child.explicitinertial = True
        geom = child.add_geom()
        geom.name = "blf_payload_geom"
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [p.radius, 0, 0]
        geom.density = 0
        geom.contype = 0
        geom.conaffinity = 0
        geom.rgba = [0.9, 0.6, 0.1, 0.8]


class PayloadEvents:
    """Pick-up (t_on > 0) and drop (t_off) of the payload during the run, on one or more models."""

    def __init__(self, cfg: PayloadCfg, mass: float, dt: float, steps: int):
        self.mass = mass
        self.radius = cfg.radius
        self.events: list[tuple[int, float]] = []  # (control period, payload mass from then on)
        if mass > 0 and cfg.t_on > 0:
            self.events.append((int(round(cfg.t_on / dt)), mass))
        if mass > 0 and cfg.t_off is not None:
            self.events.append((int(round(cfg.t_off / dt)), 0.0))
        self.events = sorted(e for e in self.events if e[0] < steps)

    def apply(self, k: int, plant_models: list[mujoco.MjModel]) -> None:
        for step, mass in self.events:
            if step == k:
                for m in plant_models:
                    b = m.body(PAYLOAD_BODY).id
                    m.body_mass[b] = mass
                    m.body_inertia[b] = 0.4 * mass * self.radius**2

    def steps(self) -> list[int]:
        return [s for s, _ in self.events]


# ------------------------------------------------------------------------------- block streams
def _advanced(rng: np.random.Generator, normals: int) -> np.random.Generator:
    """A copy of ``rng`` advanced past ``normals`` standard normal draws (drawn and discarded in
    bounded chunks: time O(normals), memory O(1))."""
    g = copy.deepcopy(rng)
    left = int(normals)
    while left > 0:
        take = min(left, 1 << 18)
        g.standard_normal(take)
        left -= take
    return g


class _Term:
    """One ``[[disturbances]]`` entry, evaluated on any block of control steps."""

    def __init__(self, d, key: str, n: int, dt: float, steps: int):
        self.kind = d.kind
        self.amp = np.broadcast_to(np.asarray(d.amplitude, float), (n,)).copy()  # N m
        if np.ndim(d.amplitude) and len(d.amplitude) != n:
            raise ConfigValueError(f"{key}.amplitude", f"expected {n} values or a scalar")
        self.mask = np.zeros(n, bool)
        if d.joints is None:
            self.mask[:] = True
        else:
            bad = [j for j in d.joints if not 0 <= j < n]
            if bad:
                raise ConfigValueError(f"{key}.joints", f"joint indices must be in 0..{n - 1}, got {bad}")
            self.mask[d.joints] = True
        self.t_on = d.t_on  # s
        self.t_off = np.inf if d.t_off is None else d.t_off  # s
        if self.t_off <= self.t_on:
            raise ConfigValueError(f"{key}.t_off", "must be after t_on")
        if d.kind == "impulse":
            self.t_off = min(self.t_off, d.t_on + d.duration)
        self.hold = 1
        if d.kind == "white":
            self.hold = 1 if d.bandwidth is None else max(1, int(round(1.0 / (2 * d.bandwidth * dt))))
        self.rows = -(-steps // self.hold)  # white: held samples over the horizon
        self.frequency = getattr(d, "frequency", 0.0)  # Hz
        self.phase = np.broadcast_to(np.asarray(getattr(d, "phase", 0.0), float), (n,)).copy()  # rad
        self.rng: np.random.Generator | None = None  # white: positioned at this term's first draw
        self._drawn = 0  # white: held samples drawn so far
        self._last = np.zeros(n)  # white: the last one

    def add_to(self, k0: int, t: np.ndarray, out: np.ndarray) -> None:
        """out += this term at the steps k0 .. k0 + len(t) - 1 (t = k dt)."""
        rows = len(t)
        on = (t >= self.t_on) & (t < self.t_off)
        if self.kind == "white":
            r0, r1 = k0 // self.hold, (k0 + rows - 1) // self.hold
            fresh = self.rng.standard_normal((r1 + 1 - self._drawn, len(self.amp)))
            if r0 < self._drawn:  # the block starts inside the last held sample of the previous one
                held, first = np.concatenate([self._last[None, :], fresh]), self._drawn - 1
            else:
                held, first = fresh, self._drawn
            self._drawn = r1 + 1
            self._last = held[-1].copy()
            idx = (k0 + np.arange(rows)) // self.hold - first
            sig = held[idx] * self.amp
        elif self.kind in ("step", "impulse"):
            sig = np.ones((rows, len(self.amp))) * self.amp
        else:
            sig = self.amp * np.sin(2 * np.pi * self.frequency * t[:, None] + self.phase)
        out += sig * on[:, None] * self.mask[None, :]


class InjectionStream:
    """The disturbance forces and sensor noise of a run, generated block by block.

    Each block holds the control steps k0 .. k0 + B - 1: ``dist`` (N m, added to the plant as
    ``qfrc_applied``, the sum of every ``[[disturbances]]`` term), ``noise_q`` (rad) and
    ``noise_qd`` (rad/s). The values are those of one draw over the whole horizon, in a fixed
    order (the white terms in list order from the disturbance stream; all q noise, then all q'
    noise, from the sensor stream), produced one block at a time: memory is one block whatever
    the horizon, and results do not depend on the block size. Blocks must be asked for in
    increasing order of k0 (the loop does so).
    """

    def __init__(self, dists: list, sensor: SensorCfg, n: int, dt: float, steps: int,
                 rng_dist: np.random.Generator, rng_sensor: np.random.Generator):
        self.n, self.dt, self.steps = n, dt, steps
        self.terms = [_Term(d, f"disturbances[{i}]", n, dt, steps) for i, d in enumerate(dists)]
        drawn = 0
        for term in self.terms:
            if term.kind == "white":
                term.rng = _advanced(rng_dist, drawn)
                drawn += term.rows * n
        self.sq = np.broadcast_to(np.asarray(sensor.q_noise, float), (n,)).copy()  # rad
        self.sqd = np.broadcast_to(np.asarray(sensor.qd_noise, float), (n,)).copy()  # rad/s
        self._rng_q = _advanced(rng_sensor, 0) if self.sq.any() else None
        self._rng_qd = _advanced(rng_sensor, steps * n if self.sq.any() else 0) if self.sqd.any() else None
        self.any_disturbance = bool(self.terms) and any(bool(t.amp.any() and t.mask.any()) for t in self.terms)

    def fill(self, k0: int, rows: int, dist: np.ndarray, noise_q: np.ndarray, noise_qd: np.ndarray) -> None:
        """Rows 0 .. rows - 1 of the (B, n) blocks for the steps k0 .. k0 + rows - 1."""
        t = (k0 + np.arange(rows)) * self.dt
        d = dist[:rows]
        d.fill(0.0)
        for term in self.terms:
            term.add_to(k0, t, d)
        if self._rng_q is not None:
            np.multiply(self._rng_q.standard_normal((rows, self.n)), self.sq, out=noise_q[:rows])
        else:
            noise_q[:rows] = 0.0
        if self._rng_qd is not None:
            np.multiply(self._rng_qd.standard_normal((rows, self.n)), self.sqd, out=noise_qd[:rows])
        else:
            noise_qd[:rows] = 0.0


def disturbance_series(dists: list, n: int, dt: float, steps: int, rng: np.random.Generator) -> np.ndarray:
    """(steps, n) disturbance forces (N m) of ``dists`` over a whole horizon, for inspection and
    tests (the loop reads them block by block from :class:`InjectionStream`; same values)."""
    stream = InjectionStream(dists, SensorCfg(), n, dt, steps, rng, np.random.default_rng(0))
    out, scratch = np.zeros((steps, n)), np.zeros((steps, n))
    stream.fill(0, steps, out, scratch, scratch)
    return out
