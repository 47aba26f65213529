"""Conditions that bind: a scenario's sinusoid reference (or its plant) adjusted so that the
exact-model computed torque along it comes within a stated fraction of one bound in turn.

A benchmark condition with ``bind = "position" | "speed" | "torque" | "infeasible"`` and a ``level``
gets, for each arm, the overrides :func:`bind` computes from the arm's own box and model:

- ``position``: every moving joint's amplitude A_j = level b1_j - abs(offset_j - q_center_j), and a
  common frequency low enough that abs(y_d') stays within 0.8 b2 (so that only the position binds);
- ``speed``: a common frequency omega = level min_j b2_j / abs(A_j), the amplitudes kept;
- ``torque``: a payload on the last body (``plant.payload.mass``, the plant only: the nominal model
  does not know it) found by bisection so that the peak of abs(M(y_d) y_d'' + c(y_d, y_d')) / tau_d,
  joints pooled, equals level (the oracle's model follows the payload, the others' do not);
- ``infeasible``: as ``position`` with level > 1: y_d leaves the box (``constraints.reference_inside
  = false``), so that tracking and the box cannot both hold: who keeps the box anyway?

The initial state is moved to y_d(0), y_d'(0) of the new reference (as the shipped scenarios start
on their reference). :func:`activity` gives how close the reference itself comes to each bound
(peak abs(y_d - q_center)/b1, abs(y_d')/b2, computed torque/tau_d): the benchmark prints it beside
the oracle's measured activity.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from blf_mujoco.errors import ConfigValueError

KINDS = ("position", "speed", "torque", "infeasible")
#: The largest abs(y_d') of the position (and infeasible) condition, as a fraction of b2.
SPEED_CAP = 0.8
#: Samples per second of the computed-torque profile.
TORQUE_RATE = 200.0  # Hz
#: Payload search: up to this many times the arm's own mass (kg / kg).
PAYLOAD_MAX_RATIO = 20.0


def _fmt(values) -> str:
    """A TOML list; round-off below 1e-12 (cos(pi/2) say) written as 0 (the schema's smallest number)."""
    return "[" + ", ".join(repr(float(v) if abs(v) >= 1e-12 else 0.0) for v in np.atleast_1d(values)) + "]"


def _sinusoid(res, key: str):
    ref = res.reference
    if ref.kind != "sinusoid":
        raise ConfigValueError(key, f"binds only a sinusoid reference; this arm's is {ref.kind!r}")
    a, w = np.asarray(ref.amplitude, float), np.asarray(ref.omega, float)
    return a, w, np.asarray(ref.phase, float), np.asarray(ref.offset, float)


def _reference_overrides(a, w, ph, off) -> list[str]:
    """The reference and the initial state on it at t = 0 (y_d(0), y_d'(0))."""
    q0 = off + a * np.sin(ph)
    qd0 = a * w * np.cos(ph)
    return [f"reference.amplitude={_fmt(a)}", f"reference.omega={_fmt(w)}", f"reference.phase={_fmt(ph)}",
            f"initial.q={_fmt(q0)}", f"initial.qd={_fmt(qd0)}"]


def torque_profile(res, payload: float | None = None, t_end: float | None = None) -> np.ndarray:
    """Peak abs(tau_j) / tau_d_j along the reference (per joint) with the plant's exact model:
    tau = M(y_d) y_d'' + bias(y_d, y_d') - passive(y_d, y_d'), sampled at :data:`TORQUE_RATE`
    (``payload``: kg on the last body, instead of the scenario's)."""
    from blf_mujoco import arms, injection
    from blf_mujoco.build import reference_context
    from blf_mujoco.references import build_reference

    cfg = res.cfg
    if payload is not None:  # at the last body's centre of mass (the scenario's own offset otherwise)
        payload_cfg = cfg.plant.payload.model_copy(update={"mass": payload, "t_on": 0.0,
                                                            "offset": payload_offset(res)})
    spec = res.build_spec()
    drawn = injection.draw_plant(cfg.plant.model_copy(update={"random": injection.PlantRandomCfg()}),
                                 res.n, np.random.default_rng(0))
    plant_cfg = cfg.plant
    if payload is not None:
        drawn["payload_mass"] = payload
        plant_cfg = plant_cfg.model_copy(update={"payload": payload_cfg})
    injection.apply_plant_error(spec, plant_cfg, drawn)
    model = arms.compile_plant(spec, res.tau_d)
    data = mujoco.MjData(model)
    ref = build_reference(res.reference, reference_context(res))
    horizon = cfg.sim.t_end if t_end is None else t_end
    k = max(2, int(math.ceil(horizon * TORQUE_RATE)))
    dt = horizon / (k - 1)
    blocks = [np.zeros((k, res.n)) for _ in range(3)]
    ref.fill(0, dt, *blocks)
    peak = np.zeros(res.n)
    for i in range(k):
        data.qpos[:] = blocks[0][i]
        data.qvel[:] = blocks[1][i]
        data.qacc[:] = blocks[2][i]
        mujoco.mj_inverse(model, data)
        peak = np.maximum(peak, np.abs(data.qfrc_inverse))
    return peak / res.tau_d


def payload_offset(res) -> list[float]:
    """The centre of mass of the arm's last body, in its frame (m): where the torque condition's
    payload sits (a payload at the body's origin would sit on the joint axis)."""
    from blf_mujoco import arms

    model = arms.nominal_model(res.cfg.model.name, res.model_params)
    return [float(v) for v in model.body_ipos[model.nbody - 1]]


def activity(res) -> dict[str, float]:
    """How close the reference comes to each bound, joints pooled: peak abs(y_d - q_center) / b1,
    abs(y_d') / b2 and the exact-model computed torque / tau_d (1: on the bound)."""
    from blf_mujoco.build import reference_context
    from blf_mujoco.references import build_reference

    ref = build_reference(res.reference, reference_context(res))
    k = max(2, int(math.ceil(res.cfg.sim.t_end * TORQUE_RATE)))
    dt = res.cfg.sim.t_end / (k - 1)
    blocks = [np.zeros((k, res.n)) for _ in range(3)]
    ref.fill(0, dt, *blocks)
    q = float(np.max(np.abs(blocks[0] - res.q_center) / res.b1))
    qd = float(np.max(np.abs(blocks[1]) / res.b2))
    return {"q": q, "qd": qd, "tau": float(np.max(torque_profile(res)))}


def bind(res, kind: str, level: float, key: str) -> list[str]:
    """The overrides that make the condition ``kind`` bind at ``level`` on this arm (module
    docstring); ConfigValueError naming ``key`` where it cannot."""
    a, w, ph, off = _sinusoid(res, key)
    moving = a != 0
    if not moving.any():
        raise ConfigValueError(key, "the reference does not move: nothing to bind")
    dist = np.abs(off - res.q_center)
    if kind in ("position", "infeasible"):
        a2 = np.where(moving, np.sign(a) * np.maximum(level * res.b1 - dist, 0.0), 0.0)
        if not (np.abs(a2[moving]) > 0).all():
            j = int(np.argmax(moving & (np.abs(a2) == 0)))
            raise ConfigValueError(key, f"joint {j}'s offset is {dist[j]:.3g} rad from the centre: it cannot reach "
                                        f"{level:g} b1 by its amplitude")
        wmax = SPEED_CAP * np.min(res.b2[moving] / np.abs(a2[moving]))
        w2 = np.where(moving, np.minimum(w, wmax), w)
        if level <= 1:
            return _reference_overrides(a2, w2, ph, off)
        # y_d leaves the box: start on it where it is inside (at its offset, phase 0, moving)
        return _reference_overrides(a2, w2, np.zeros_like(ph), off) + ["constraints.reference_inside=false"]
    if kind == "speed":
        w2 = np.full_like(w, level * np.min(res.b2[moving] / np.abs(a[moving])))
        return _reference_overrides(a, np.where(moving, w2, w), ph, off)
    if kind == "torque":
        base = float(np.max(torque_profile(res, payload=0.0)))
        if base >= level:
            raise ConfigValueError(key, f"the computed torque already reaches {base:.3g} tau_d without a payload")
        arm_mass = float(sum(b.mass for b in res.build_spec().bodies if b.name != "world"))
        hi = PAYLOAD_MAX_RATIO * max(arm_mass, 1e-3)
        if float(np.max(torque_profile(res, payload=hi))) < level:
            raise ConfigValueError(key, f"a payload of {hi:.3g} kg on the last body does not bring the computed "
                                        f"torque to {level:g} tau_d (the loaded joints do not carry gravity)")
        lo = 0.0
        for _ in range(40):  # bisection on the payload mass, to 1e-12 of the range
            mid = 0.5 * (lo + hi)
            if float(np.max(torque_profile(res, payload=mid))) < level:
                lo = mid
            else:
                hi = mid
        m = 0.5 * (lo + hi)
        return [f"plant.payload.mass={m!r}", "plant.payload.t_on=0.0", f"plant.payload.offset={_fmt(payload_offset(res))}"]
    raise ConfigValueError(key, f"unknown kind {kind!r}; known: {', '.join(KINDS)}")
