"""MJCF model registry.

A model is registered under a name with a builder that returns a fresh ``mujoco.MjSpec``. The same
spec is compiled twice, separately: once for the simulated plant (:func:`compile_plant`) and once
for the controller's nominal model (:func:`compile_nominal`), which a scenario may perturb. The
builder is called anew for each, so the two never share memory.

Every arm model follows the same conventions (checked by :func:`check_arm`): only hinge (or
slide) joints, nq = nv = n, one ``<motor>`` per joint with gear 1 in joint order, every element
that the code reads looked up by name, every number of the compiled model finite.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
from pydantic import Field

from blf_mujoco import shipped
from blf_mujoco.registry import Registry
from blf_mujoco.schema import NonNegativeFloat, PositiveFloat, StrictModel

MODELS_DIR = shipped.MODELS_DIR

# ---------------------------------------------------------------------------- MuJoCo's warnings
#: MuJoCo's warnings (a bad XML value, a diverging state, ...) go to this logger, which has no
#: handler of its own: a library prints nothing. ``blf-mujoco`` shows them on stderr unless
#: ``--quiet``; a run counts them in metrics["mujoco_warnings"] either way (MjData.warning).
#: MuJoCo's default handler would print them and append them to MUJOCO_LOG.TXT in the current folder.
MUJOCO_LOGGER = logging.getLogger("mujoco")
MUJOCO_LOGGER.addHandler(logging.NullHandler())
_captures: list[list[str]] = []


def log_mujoco_warning(message: str) -> None:
    MUJOCO_LOGGER.warning(message.strip())


def _mujoco_warning(message: str) -> None:
    if _captures:
        _captures[-1].append(message.strip())
    else:
        log_mujoco_warning(message)


@contextlib.contextmanager
def mujoco_warnings_captured() -> Iterator[list[str]]:
    """Within the block, MuJoCo's warnings are collected in the list it gives, not logged (whatever
    handler was installed since, e.g. dm_control's, is put back after it)."""
    box: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_mujoco_warning)
    _captures.append(box)
    try:
        yield box
    finally:
        _captures.remove(box)
        mujoco.set_mju_user_warning(previous)


mujoco.set_mju_user_warning(_mujoco_warning)  # before any model of the package is compiled

_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
#: Integrators the plant supports. RK4 is left out on purpose: the plant splits each step into
#: ``mj_step1`` (state-dependent quantities, read as ground truth at the control instant) and
#: ``mj_step2`` (integration with the new ctrl), and MuJoCo runs that split with Euler under RK4.
INTEGRATORS = tuple(_INTEGRATORS)


class NoParams(StrictModel):
    """Models without parameters accept an empty ``[model.params]`` only."""


@dataclass(frozen=True)
class ModelEntry:
    name: str
    build: Callable[[StrictModel], mujoco.MjSpec]
    params: type[StrictModel]
    description: str
    #: ``limits(params) -> {"lower", "upper", "velocity", "effort"}`` per joint (rad, rad/s, N m;
    #: NaN where the source gives none), e.g. from a URDF's <limit>; None: read from the compiled
    #: MJCF (:func:`joint_limits`)
    limits: Callable[[StrictModel], dict[str, np.ndarray]] | None = None

    def builder(self, params: StrictModel | None = None) -> mujoco.MjSpec:
        """A fresh MjSpec (default parameters when ``params`` is None); a builder that returns
        anything else is a ConfigValueError on model.name."""
        return MODELS.check_built(self.name, self.build(params if params is not None else self.params()), "model.name")


#: The models (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.models``).
MODELS: Registry[ModelEntry] = Registry("models", "model", key_field="name", group="blf_mujoco.models",
                                        built=("mujoco", "MjSpec"))


def register_model(name: str, description: str, params: type[StrictModel] = NoParams, limits=None):
    """Decorator: register ``build(params) -> MjSpec`` under ``name`` (``limits``: see
    :class:`ModelEntry`)."""

    def deco(build: Callable[[StrictModel], mujoco.MjSpec]):
        MODELS.add(ModelEntry(name, build, params, description, limits))
        return build

    return deco


def model_names() -> list[str]:
    return MODELS.kinds()


def get_model(name: str) -> ModelEntry:
    return MODELS.get(name)


def _from_file(filename: str) -> Callable[[StrictModel], mujoco.MjSpec]:
    path = MODELS_DIR / filename

    def build(params: StrictModel) -> mujoco.MjSpec:
        return mujoco.MjSpec.from_file(str(path))

    return build


register_model("one_link", "the paper's one-link arm, eq. (44)")(_from_file("one_link.xml"))
register_model("two_link", "planar two-link arm in a vertical plane")(_from_file("two_link.xml"))


class RobotParams(StrictModel):
    """Parameters of the example-robot-data arms."""

    armature: NonNegativeFloat = 0.0  # kg m^2, added to every arm joint (rotor inertia the URDF omits)
    contacts: bool = False  # collisions between links and with the floor (off: no contact forces)


def _robot_limits(name: str) -> dict[str, np.ndarray]:
    from blf_mujoco import robots

    return robots.urdf_limits(name)


def _robot(name: str) -> Callable[[StrictModel], mujoco.MjSpec]:
    def build(params: RobotParams) -> mujoco.MjSpec:
        from blf_mujoco import robots

        return robots.build_spec(name, armature=params.armature, contacts=params.contacts)

    return build


for _name, _desc in (("panda", "Franka Panda (7 DOF) from example-robot-data, fingers removed"),
                     ("xarm7", "UFactory xArm7 (7 DOF) from example-robot-data"),
                     ("ur5", "Universal Robots UR5 (6 DOF) from example-robot-data")):
    register_model(_name, _desc, RobotParams, limits=lambda p, _n=_name: _robot_limits(_n))(_robot(_name))


def _erd(name: str) -> Callable[[StrictModel], mujoco.MjSpec]:
    def build(params: RobotParams) -> mujoco.MjSpec:
        from blf_mujoco import arm_import

        return arm_import.build_erd(name, armature=params.armature, contacts=params.contacts)

    return build


def _register_imported_arms() -> None:
    """Every fixed-base arm of the installed example-robot-data (``erd_<file>``), and ``file``: an
    arm from any MJCF or URDF file (blf_mujoco/arm_import.py)."""
    from blf_mujoco import arm_import

    for name, (path, chain) in arm_import.erd_arms().items():
        register_model(f"erd_{name}", f"{path.stem} ({len(chain)} DOF) from example-robot-data, gripper removed",
                       RobotParams, limits=lambda p, _n=name: arm_import.erd_limits(_n))(_erd(name))
    register_model("file", "an arm from an MJCF or URDF file ([model.params] file, joints, lock)",
                   arm_import.FileArmParams, limits=arm_import.file_arm_limits)(arm_import.build_file_arm)


class SerialArmParams(StrictModel):
    """The parametric serial arm (``model.name = "serial_arm"``)."""

    n: int = Field(default=3, ge=1, le=7)  # joints
    axes: str = Field(default="zyy", pattern="^[xyz]+$")  # joint axes, repeated to length n
    link_length: PositiveFloat = 0.4  # m, first link; later links scale by length_ratio
    length_ratio: PositiveFloat = 0.8
    link_mass: PositiveFloat = 2.0  # kg, first link; later links scale by mass_ratio
    mass_ratio: PositiveFloat = 0.7
    link_radius: PositiveFloat = 0.04  # m, for the inertia of each link (solid cylinder)
    damping: NonNegativeFloat = 0.5  # N m s/rad, every joint
    armature: NonNegativeFloat = 0.0  # kg m^2, every joint (reflected rotor inertia)


@register_model("serial_arm", "parametric serial arm, 1-7 joints", SerialArmParams)
def build_serial_arm(p: SerialArmParams) -> mujoco.MjSpec:
    """A chain of n uniform cylindrical links along +z, joint i about axis ``axes[i % len(axes)]``.

    Link i (0-based) has length L_i = link_length * length_ratio^i, mass m_i = link_mass *
    mass_ratio^i, centre of mass at L_i / 2 and the inertia of a solid cylinder of radius
    link_radius about its centre. At q = 0 the arm points straight up, so joints about x or y carry
    gravity as soon as they move.
    """
    spec = mujoco.MjSpec()
    spec.modelname = f"serial_arm_{p.n}"
    spec.option.timestep = 0.001
    spec.option.gravity = [0, 0, -9.81]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    world = spec.worldbody
    light = world.add_light()
    light.name = "key"
    light.pos = [0.5, -1.5, 3.0]
    light.dir = [-0.2, 0.5, -1.0]
    reach = sum(p.link_length * p.length_ratio**i for i in range(p.n))
    cam = world.add_camera()
    cam.name = "side"
    from blf_mujoco.robots import look_at

    cam.pos = [0.6 * reach, -2.0 * reach - 0.4, 0.9 * reach]
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = look_at(cam.pos, [0.0, 0.0, 0.5 * reach])
    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [2.0 * reach, 2.0 * reach, 0.05]
    floor.rgba = [0.85, 0.85, 0.85, 1.0]
    floor.contype = 0
    floor.conaffinity = 0
    parent = world
    axis_vec = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}
    z = 0.0
    for i in range(p.n):
        L = p.link_length * p.length_ratio**i
        m = p.link_mass * p.mass_ratio**i
        r = p.link_radius
        body = parent.add_body()
        body.name = f"link{i + 1}"
        body.pos = [0, 0, z]
        body.mass = m
        body.ipos = [0, 0, L / 2]
        ixx = m * (3 * r**2 + L**2) / 12
        body.inertia = [ixx, ixx, m * r**2 / 2]
        body.explicitinertial = True
        joint = body.add_joint()
        joint.name = f"joint{i + 1}"
        joint.type = mujoco.mjtJoint.mjJNT_HINGE
        joint.axis = axis_vec[p.axes[i % len(p.axes)]]
        joint.damping = [p.damping, 0.0, 0.0]
        joint.armature = p.armature
        geom = body.add_geom()
        geom.name = f"link{i + 1}_visual"
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        geom.fromto = [0, 0, 0, 0, 0, L]
        geom.size = [r * 0.8, 0, 0]
        geom.contype = 0
        geom.conaffinity = 0
        geom.density = 0
        geom.rgba = [0.2 + 0.1 * i, 0.45, 0.8 - 0.08 * i, 1]
        parent = body
        z = L
    for i in range(p.n):
        act = spec.add_actuator()
        act.name = f"motor{i + 1}"
        act.target = f"joint{i + 1}"
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [1, 0, 0, 0, 0, 0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-1.0, 1.0]
    key = spec.add_key()
    key.name = "home"
    key.qpos = [0.0] * p.n
    return spec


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


def joint_limits(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Limits an MJCF states per joint: ``range`` where the joint is limited, ``actuatorfrcrange``
    where it is limited (the larger magnitude of its two ends); MJCF has no velocity limits (NaN)."""
    n = model.njnt
    nan = np.full(n, np.nan)
    lower, upper, effort = nan.copy(), nan.copy(), nan.copy()
    for j in range(n):
        if model.jnt_limited[j]:
            lower[j], upper[j] = model.jnt_range[j]
        if model.jnt_actfrclimited[j]:
            effort[j] = float(np.max(np.abs(model.jnt_actfrcrange[j])))
    return {"lower": lower, "upper": upper, "velocity": nan.copy(), "effort": effort}


def model_limits(entry: ModelEntry, params: StrictModel, compiled: mujoco.MjModel) -> dict[str, np.ndarray]:
    """The limits of a registered model: its own ``limits`` where it has them, else the MJCF's."""
    if entry.limits is not None:
        return {k: np.asarray(v, dtype=float) for k, v in entry.limits(params).items()}
    return joint_limits(compiled)


#: MjModel array prefixes: the element each row belongs to (its count, object type, word).
_ELEMENTS = {
    "body": ("nbody", mujoco.mjtObj.mjOBJ_BODY, "body"),
    "jnt": ("njnt", mujoco.mjtObj.mjOBJ_JOINT, "joint"),
    "dof": ("nv", mujoco.mjtObj.mjOBJ_JOINT, "joint"),  # a dof is named by its joint
    "geom": ("ngeom", mujoco.mjtObj.mjOBJ_GEOM, "geom"),
    "site": ("nsite", mujoco.mjtObj.mjOBJ_SITE, "site"),
    "cam": ("ncam", mujoco.mjtObj.mjOBJ_CAMERA, "camera"),
    "light": ("nlight", mujoco.mjtObj.mjOBJ_LIGHT, "light"),
    "mesh": ("nmesh", mujoco.mjtObj.mjOBJ_MESH, "mesh"),
    "mat": ("nmat", mujoco.mjtObj.mjOBJ_MATERIAL, "material"),
    "actuator": ("nu", mujoco.mjtObj.mjOBJ_ACTUATOR, "actuator"),
    "tendon": ("ntendon", mujoco.mjtObj.mjOBJ_TENDON, "tendon"),
    "eq": ("neq", mujoco.mjtObj.mjOBJ_EQUALITY, "equality"),
    "sensor": ("nsensor", mujoco.mjtObj.mjOBJ_SENSOR, "sensor"),
    "key": ("nkey", mujoco.mjtObj.mjOBJ_KEY, "keyframe"),
    "qpos": ("nq", mujoco.mjtObj.mjOBJ_JOINT, "joint"),  # qpos0, qpos_spring: by the joint of the address
}
#: What a model file states, checked (and so named) before the arrays MuJoCo derives from them.
_STATED = ("body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia",
           "jnt_pos", "jnt_axis", "jnt_range", "jnt_stiffness", "jnt_margin", "jnt_actfrcrange", "qpos0",
           "qpos_spring", "dof_damping", "dof_armature", "dof_frictionloss", "geom_size", "geom_pos",
           "geom_quat", "geom_friction", "site_pos", "site_quat", "site_size", "actuator_gear",
           "actuator_ctrlrange", "actuator_forcerange", "actuator_gainprm", "actuator_biasprm", "key_qpos")


def check_finite(model: mujoco.MjModel) -> None:
    """ValueError naming the first element with a non-finite (NaN or infinite) number in the
    compiled model, e.g. ``joint 'j2': damping is not finite``: what the file states (masses,
    inertias, positions, ranges, damping, armature, geom sizes, options, ...) first, then every
    other floating-point array of the model (which MuJoCo derives from those)."""
    opt = model.opt
    for name in dir(opt):
        if not name.startswith("_"):
            value = getattr(opt, name)
            if isinstance(value, (float, np.ndarray)) and not np.isfinite(np.asarray(value, float)).all():
                raise ValueError(f"option: {name} is not finite")
    names = [a for a in dir(model) if not a.startswith("_") and a.split("_")[0] in _ELEMENTS and "_" in a]
    names.sort(key=lambda a: (_STATED.index(a) if a in _STATED else len(_STATED)))
    for attr in names:
        try:
            values = getattr(model, attr)
        except Exception:  # noqa: BLE001 - a binding that is not an array
            continue
        if not isinstance(values, np.ndarray) or values.dtype.kind != "f" or np.isfinite(values).all():
            continue
        prefix, _, field = attr.partition("_")
        count, obj, word = _ELEMENTS[prefix]
        if values.shape[0] != getattr(model, count):  # not one row per element (e.g. mesh vertices)
            raise ValueError(f"{attr} is not finite")
        row = int(np.flatnonzero(~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1))[0])
        if prefix == "dof":
            row = int(model.dof_jntid[row])
        elif prefix == "qpos":
            row = int(np.flatnonzero(model.jnt_qposadr <= row)[-1])
            field = attr
        label = mujoco.mj_id2name(model, obj, row)
        label = f"'{label}'" if label else f"#{row}"
        raise ValueError(f"{word} {label}: {field} is not finite")


def check_arm(model: mujoco.MjModel) -> list[str]:
    """Return the names of the arm's joints after checking the arm conventions (ValueError if not),
    every number of the model finite among them (:func:`check_finite`)."""
    check_finite(model)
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


_register_imported_arms()
