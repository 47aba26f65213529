"""Compiling an arm's spec for its two roles, and a small cache so one run compiles once per role.

The simulated plant (:func:`compile_plant`: motor ctrlrange from tau_d, the run's timestep and
integrator, MuJoCo's automatic reset off) and the controller's nominal model
(:func:`compile_nominal`: masses scaled by ``[nominal] mass_scale``) are compiled from separate
fresh specs, so the two never share memory.

:func:`nominal_model` compiles a registered model's nominal once per (model name, parameters as
JSON, stamp, mass scale) and hands out copies (``copy.copy`` of an MjModel is MuJoCo's
``mj_copyModel``: the same numbers, its own memory), so that the scenario's probe (phase 2), the
run's nominal model and every later run of the same model in the process share one compilation.
The plant is compiled once per run (its model error is drawn per run); the oracle controller gets a
copy of it (blf_mujoco/build.py).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from blf_mujoco.arms.registry import get_model
from blf_mujoco.schema import StrictModel

_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
#: Integrators the plant supports. RK4 is left out on purpose: the plant splits each step into
#: ``mj_step1`` (state-dependent quantities, read as ground truth at the control instant) and
#: ``mj_step2`` (integration with the new ctrl), and MuJoCo runs that split with Euler under RK4.
INTEGRATORS = tuple(_INTEGRATORS)

#: nominal_model's cache: (ModelEntry.key, mass scale) -> compiled model; the oldest goes first
_NOMINAL: dict[tuple, mujoco.MjModel] = {}
_NOMINAL_SIZE = 16


def _apply_sim_options(spec: mujoco.MjSpec, timestep: float | None, integrator: str | None) -> None:
    if timestep is not None:
        spec.option.timestep = timestep
    if integrator is not None:
        spec.option.integrator = _INTEGRATORS[integrator]


def compile_plant(
    spec: mujoco.MjSpec,
    tau_d: np.ndarray,
    timestep: float | None = None,
    integrator: str | None = None,
) -> mujoco.MjModel:
    """Compile the simulated plant: motor ctrlrange = [-tau_d, tau_d] (N m), limited.

    MuJoCo's automatic reset on bad accelerations is disabled so that a diverging run keeps its
    non-finite state for the runner to report instead of silently restarting from qpos0.
    """
    motors = list(spec.actuators)
    if len(motors) != len(tau_d):
        raise ValueError(f"model has {len(motors)} actuators, tau_d has {len(tau_d)} entries")
    for act, bound in zip(motors, tau_d):
        act.ctrlrange = [-float(bound), float(bound)]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    _apply_sim_options(spec, timestep, integrator)
    model = spec.compile()
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    return model


def scale_masses(spec: mujoco.MjSpec, scale: float) -> None:
    """Every body's mass and inertia times ``scale`` (so M(q) and gravity scale by it)."""
    for body in spec.bodies:
        if body.name == "world":
            continue
        body.mass = body.mass * scale
        body.inertia = np.asarray(body.inertia) * scale
        if not np.isnan(body.fullinertia[0]):
            body.fullinertia = np.asarray(body.fullinertia) * scale


def compile_nominal(spec: mujoco.MjSpec, mass_scale: float = 1.0) -> mujoco.MjModel:
    """Compile the controller's nominal model, with every body's mass and inertia scaled.

    Scaling mass and inertia together by ``mass_scale`` scales M(q) by the same factor. The nominal
    model is used only for M(q) (eq. 12, 19) and, by some baselines, gravity; it is never stepped.
    """
    if mass_scale != 1.0:
        scale_masses(spec, mass_scale)
    return spec.compile()


def nominal_model(name: str, params: StrictModel | None = None, mass_scale: float = 1.0) -> mujoco.MjModel:
    """The nominal model of the registered model ``name`` (:func:`compile_nominal` of a fresh spec),
    compiled once per (name, parameters, stamp, mass scale) and returned as the caller's own copy."""
    entry = get_model(name)
    key = (entry.key(params), float(mass_scale))
    model = _NOMINAL.get(key)
    if model is None:
        model = compile_nominal(entry.builder(params), mass_scale)
        if len(_NOMINAL) >= _NOMINAL_SIZE:
            _NOMINAL.pop(next(iter(_NOMINAL)))
        _NOMINAL[key] = model
    return copy.copy(model)


def clear_compile_cache() -> None:
    _NOMINAL.clear()
