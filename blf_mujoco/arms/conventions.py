"""The arm conventions and what is read off a compiled arm.

Every arm model follows the same conventions (checked by :func:`check_arm`): only hinge (or slide)
joints, nq = nv = n, one ``<motor>`` per joint with gear 1 in joint order, every element that the
code reads looked up by name, every number of the compiled model finite (:func:`check_finite`).
:func:`joint_limits` / :func:`model_limits` give the per-joint limits, :func:`inertia_report` the
physical plausibility of every body's inertia (docs/models.md).
"""

from __future__ import annotations

import mujoco
import numpy as np

from blf_mujoco.arms.registry import ModelEntry
from blf_mujoco.schema import StrictModel

#: model_limits' cache: ModelEntry.key -> limits (the oldest entry goes first when it is full)
_LIMITS: dict[tuple, dict[str, np.ndarray]] = {}
_LIMITS_SIZE = 64


def clear_limits_cache() -> None:
    _LIMITS.clear()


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
    """The limits of a registered model: its own ``limits`` where it has them (read once per model
    and parameters, then from a cache), else the MJCF's. The arrays are the caller's own."""
    if entry.limits is None:
        return joint_limits(compiled)
    key = entry.key(params)
    if key not in _LIMITS:
        if len(_LIMITS) >= _LIMITS_SIZE:
            _LIMITS.pop(next(iter(_LIMITS)))
        _LIMITS[key] = {k: np.asarray(v, dtype=float).copy() for k, v in entry.limits(params).items()}
    return {k: v.copy() for k, v in _LIMITS[key].items()}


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


def inertia_report(model: mujoco.MjModel) -> list[dict]:
    """Physical plausibility of every body's inertia.

    Two tests that any rigid body must pass:
    - triangle inequality of the principal moments: I_a + I_b >= I_c;
    - radius of gyration about each principal axis, sqrt(I / m), at most the largest distance from
      the centre of mass to any point of the body's geoms (I = integral of r^2 dm <= m r_max^2).
    Returns one dict per body with mass > 0: name, mass (kg), principal moments (kg m^2), radius of
    gyration (m), r_max (m), and the list of failed tests.
    """
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = []
    for b in range(1, model.nbody):
        mass = float(model.body_mass[b])
        if mass <= 0:
            continue
        I = np.sort(model.body_inertia[b])
        rg = float(np.sqrt(I[-1] / mass))
        com = data.xipos[b]
        geoms = np.flatnonzero(model.geom_bodyid == b)
        r_max = max((float(np.linalg.norm(data.geom_xpos[g] - com) + model.geom_rbound[g]) for g in geoms),
                    default=float("nan"))
        issues = []
        if I[0] + I[1] < I[2] * (1 - 1e-9):
            issues.append("triangle inequality")
        if np.isfinite(r_max) and rg > r_max:
            issues.append(f"radius of gyration {rg:.3f} m > body extent {r_max:.3f} m")
        out.append({"body": model.body(b).name, "mass": mass, "principal": [float(x) for x in I],
                    "radius_of_gyration": rg, "r_max": r_max, "issues": issues})
    return out
