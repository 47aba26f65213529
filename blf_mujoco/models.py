"""MJCF model registry.

A model is registered under a name with a builder that returns a fresh ``mujoco.MjSpec``. The same
spec is compiled twice, separately: once for the simulated plant (:func:`compile_plant`) and once
for the controller's nominal model (:func:`compile_nominal`), which a scenario may perturb. The
builder is called anew for each, so the two never share memory.

Every arm model follows the same conventions (checked by :func:`check_arm`): only hinge (or
slide) joints, nq = nv = n, one ``<motor>`` per joint with gear 1 in joint order, every element
that the code reads looked up by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"

_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
#: Integrators the plant supports. RK4 is left out on purpose: the plant splits each step into
#: ``mj_step1`` (state-dependent quantities, read as ground truth at the control instant) and
#: ``mj_step2`` (integration with the new ctrl), and MuJoCo runs that split with Euler under RK4.
INTEGRATORS = tuple(_INTEGRATORS)


@dataclass(frozen=True)
class ModelEntry:
    name: str
    builder: Callable[[], mujoco.MjSpec]
    description: str


_REGISTRY: dict[str, ModelEntry] = {}


def register_model(name: str, description: str):
    """Decorator: register ``builder() -> MjSpec`` under ``name``."""

    def deco(builder: Callable[[], mujoco.MjSpec]):
        if name in _REGISTRY:
            raise ValueError(f"model {name!r} registered twice")
        _REGISTRY[name] = ModelEntry(name, builder, description)
        return builder

    return deco


def model_names() -> list[str]:
    return sorted(_REGISTRY)


def get_model(name: str) -> ModelEntry:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown model {name!r}; known: {', '.join(model_names())}") from None


def _from_file(filename: str) -> Callable[[], mujoco.MjSpec]:
    path = MODELS_DIR / filename

    def builder() -> mujoco.MjSpec:
        return mujoco.MjSpec.from_file(str(path))

    return builder


register_model("one_link", "the paper's one-link arm, eq. (44)")(_from_file("one_link.xml"))
register_model("two_link", "planar two-link arm in a vertical plane")(_from_file("two_link.xml"))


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


def compile_nominal(spec: mujoco.MjSpec, mass_scale: float = 1.0) -> mujoco.MjModel:
    """Compile the controller's nominal model, with every body's mass and inertia scaled.

    Scaling mass and inertia together by ``mass_scale`` scales M(q) by the same factor. The nominal
    model is used only for M(q) (eq. 12, 19); it is never stepped.
    """
    for body in spec.bodies:
        if body.name == "world":
            continue
        body.mass = body.mass * mass_scale
        body.inertia = np.asarray(body.inertia) * mass_scale
        if not np.isnan(body.fullinertia[0]):
            body.fullinertia = np.asarray(body.fullinertia) * mass_scale
    return spec.compile()


def check_arm(model: mujoco.MjModel) -> list[str]:
    """Return the names of the arm's joints after checking the arm conventions (ValueError if not)."""
    n = model.nu
    if model.nq != n or model.nv != n or model.njnt != n:
        raise ValueError(f"expected nq = nv = njnt = nu, got nq={model.nq} nv={model.nv} "
                         f"njnt={model.njnt} nu={model.nu}")
    names = []
    for i in range(n):
        jtype = model.jnt_type[i]
        if jtype not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"joint {i} is neither hinge nor slide")
        if model.actuator_trntype[i] != int(mujoco.mjtTrn.mjTRN_JOINT) or model.actuator_trnid[i, 0] != i:
            raise ValueError(f"actuator {i} does not drive joint {i}")
        if model.actuator_gear[i, 0] != 1.0:
            raise ValueError(f"actuator {i} has gear {model.actuator_gear[i, 0]}, expected 1")
        name = model.joint(i).name
        if not name:
            raise ValueError(f"joint {i} has no name")
        names.append(name)
    return names
