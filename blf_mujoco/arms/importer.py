"""The importer: an arm from any MJCF (``.xml``) or URDF (``.urdf``) file (the ``file`` model,
example-robot-data's ``erd_*`` arms, and the shipped Panda, xArm7 and UR5 of blf_mujoco/arms/erd.py).

:func:`load_arm` turns a robot file into a spec that follows the arm conventions of
:func:`blf_mujoco.arms.conventions.check_arm` (hinge/slide joints only, nq = nv = njnt = nu, one
torque motor per joint with gear 1, in joint order):

1. URDF only (:mod:`blf_mujoco.arms.urdf`): ``package://NAME/...`` mesh paths are resolved
   against the installed example-robot-data, then against the URDF's own folders; relative paths
   against the URDF's folder; ``drop_links`` are removed with their joints; ``<mimic>``
   couplings are removed (a mimic joint follows another: it is left out of the default chain,
   welded like any removed joint, and refused in ``joints``);
   MuJoCo's URDF extension is added (keep visuals, no inertia balancing, no fusing of static
   bodies). MuJoCo reads each ``<limit effort>`` as a joint ``actuatorfrcrange``. A ``<limit>``
   number that is not finite is an error, and so is an inverted range (lower > upper; also an
   MJCF ``range``) on a chosen or locked joint; lower = upper is no range.
2. Meshes in a format MuJoCo does not read (COLLADA ``.dae`` ...) are dropped with the geoms that
   use them (one report line); a mesh file that does not exist, or a readable file that MuJoCo
   fails to parse, is an error.
3. The chosen joints (``joints``, base to tip, in the file's tree order; default: every
   hinge/slide joint) stay; every other joint is deleted, which welds its body to its parent at the
   joint's reference position, or, when listed in ``lock``, at the given value, inside the joint's
   range (the body's frame is rotated about the hinge axis through the joint anchor, or translated
   along the slide axis, by ``value - ref``). A free joint above a chosen joint (a floating base) is
   an error.
4. Every actuator is deleted and one ``<motor>`` per chosen joint is added (gear 1, ctrllimited,
   named ``<joint>_motor``; :func:`~blf_mujoco.arms.compile.compile_plant` sets ctrlrange = tau_d). Equality
   constraints, tendons that wrap removed joints and sensors of removed elements are deleted: the
   arm is an open chain of independent joints. Joint friction loss is set to 0 and the joints'
   ``actuatorfrcrange`` is removed (recorded in :class:`ArmLimits`; the motors' ctrlrange is the
   only torque bound, so the applied torque is the commanded one).
5. Contacts are disabled unless ``contacts`` is true; a light, a ``side`` camera and a floor are
   added when the file has none (:func:`blf_mujoco.arms.scene.add_scene`, placed by ``scene`` or
   else from the arm, :func:`~blf_mujoco.arms.scene.auto_view`); RK4 becomes Euler (the plant
   does not support RK4); URDFs get timestep 1 ms and Euler.
6. The mass and inertia MuJoCo derives from a body's geoms is written into the spec as an
   explicit inertial, so :func:`~blf_mujoco.arms.compile.scale_masses` (``[nominal]
   mass_scale``) scales every body; an inertial the file states is kept as stated (a URDF's full
   inertia matrix too, so the shipped arms scale exactly as the URDF's numbers do).
7. Every keyframe is restricted to the chosen joints (qpos, qvel; ctrl and act cleared); a ``home``
   keyframe is kept: the file's ``home``, else its first keyframe, else q = 0 clamped into the
   joint ranges.

Every number of the file and of the model compiled from it must be finite (a NaN MuJoCo would
take as "not given", e.g. a geom's mass, too): else one line names the element. MuJoCo's warnings
while it reads the file are passed on (logger ``mujoco``, and the report) only once the file is
accepted. Everything that cannot be honoured raises ``ValueError`` (:class:`ArmFileError`, with
the ``[model.params]`` key it concerns) with one line naming the file and the element.

A load is done once per (file, its size and modification time, the arguments): later calls get
copies of the spec, the limits and the report from a small cache (the meshes a file names are not
part of the key), so reading an arm's limits does not import it again; MuJoCo's warnings are
logged on the first load only.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from blf_mujoco.arms.conventions import check_arm, check_finite
from blf_mujoco.arms.mjwarnings import log_mujoco_warning, mujoco_warnings_captured
from blf_mujoco.arms.scene import add_motors, add_scene, auto_view
from blf_mujoco.arms.specedit import by_id, chain_ancestors, drop_unreadable_meshes, explicit_inertias, lock_body
from blf_mujoco.arms.urdf import READABLE_MESHES, ArmFileError, prepare_urdf, stated_nan
from blf_mujoco.arms.urdf import err as _err
from blf_mujoco.schema import NonNegativeFloat, StrictModel

__all__ = ["ArmFileError", "ArmLimits", "FileArmParams", "READABLE_MESHES", "add_armature", "build_file_arm",
           "file_arm_limits", "file_stamp", "load_arm"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_FREE = int(mujoco.mjtJoint.mjJNT_FREE)
_JTYPE = {int(_HINGE): "hinge", int(_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_BALL): "ball",
          int(_FREE): "free"}
_ACTUATOR_KIND = {int(mujoco.mjtBias.mjBIAS_NONE): "motor", int(mujoco.mjtBias.mjBIAS_AFFINE): "servo",
                  int(mujoco.mjtBias.mjBIAS_MUSCLE): "muscle"}


@dataclass
class ArmLimits:
    """Per chosen joint, NaN where the file gives none."""

    q_lo: np.ndarray  # rad (or m for slide)
    q_hi: np.ndarray
    qd_max: np.ndarray  # rad/s (URDF <limit velocity>; MJCF has none: NaN)
    tau_max: np.ndarray  # N m (URDF <limit effort>, MJCF actuatorfrcrange, or actuator range x gear)
    sources: dict[str, str] = field(default_factory=dict)  # which element each limit came from

    def as_dict(self) -> dict[str, np.ndarray]:
        """The ``{"lower", "upper", "velocity", "effort"}`` dict of :class:`arms.ModelEntry` limits."""
        return {"lower": self.q_lo, "upper": self.q_hi, "velocity": self.qd_max, "effort": self.tau_max}


#: load_arm's cache: key -> (spec, limits, report); the oldest goes first when it is full
_LOADED: dict[tuple, tuple[mujoco.MjSpec, ArmLimits, list[str]]] = {}
_LOADED_SIZE = 32


def file_stamp(path: str | Path) -> tuple:
    """What a load of ``path`` depends on besides the arguments: the resolved path, its size and
    modification time (None when the file is missing)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return (str(p), None)
    return (str(p.resolve()), st.st_size, st.st_mtime_ns)


def _frozen(value):
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def load_arm(path: str | Path, joints: Sequence[str] | None = None, lock: Mapping[str, float] | None = None,
             contacts: bool = False, *, drop_links: Sequence[str] = (), home: Sequence[float] | None = None,
             scene: Mapping | None = None) -> tuple[mujoco.MjSpec, ArmLimits, list[str]]:
    """An arm from any MJCF (.xml) or URDF (.urdf) file: the spec (ready for
    :func:`blf_mujoco.arms.compile.compile_plant` / ``compile_nominal``), its limits, and the report
    lines (what was removed, locked or replaced); each the caller's own copy.

    ``drop_links`` (URDF only): links removed with the joints that carry them before anything else;
    ``home``: the ``home`` keyframe's q (one value per chosen joint) when the file has none;
    ``scene``: keyword arguments of :func:`blf_mujoco.arms.scene.add_scene` over the ones
    :func:`~blf_mujoco.arms.scene.auto_view` derives from the arm."""
    path = Path(path)
    lock = {str(k): float(v) for k, v in (lock or {}).items()}
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    key = (file_stamp(path), None if joints is None else tuple(str(j) for j in joints), _frozen(lock),
           bool(contacts), tuple(drop_links), None if home is None else tuple(float(x) for x in home),
           _frozen(scene or {}))
    if key not in _LOADED:
        loaded = _load_arm(path, joints, lock, contacts, tuple(drop_links), home, dict(scene or {}))
        if len(_LOADED) >= _LOADED_SIZE:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = loaded
    spec, lim, report = _LOADED[key]
    return spec.copy(), copy.deepcopy(lim), list(report)


def clear_load_cache() -> None:
    _LOADED.clear()


def _load_arm(path: Path, joints: Sequence[str] | None, lock: dict[str, float], contacts: bool,
              drop_links: tuple[str, ...], home: Sequence[float] | None,
              scene: dict) -> tuple[mujoco.MjSpec, ArmLimits, list[str]]:
    report: list[str] = []
    suffix = path.suffix.lower()
    urdf = suffix == ".urdf"
    if suffix not in (".urdf", ".xml", ".mjcf"):
        raise _err(path, f"unknown file type '{path.suffix}' (expected .xml or .urdf)")
    if drop_links and not urdf:
        raise _err(path, "drop_links applies to URDF files only")
    mimics: dict[str, str] = {}
    # MuJoCo's warnings while it reads the file (e.g. "XML contains a 'NaN'") are kept until the
    # file is known to be good: a refused file is the one line of its error.
    with mujoco_warnings_captured() as parse_warnings:
        try:
            if urdf:
                text, urdf_lim, mimics = prepare_urdf(path, report, drop_links)
                spec = mujoco.MjSpec.from_string(text)
                spec.modelname = spec.modelname or path.stem
            else:
                spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as exc:
            if str(exc).startswith(path.name + ":"):
                raise
            raise _err(path, f"does not parse: {exc}") from None
        if not urdf:
            drop_unreadable_meshes(spec, path, report)
        try:
            ref, failed = spec.compile(), None
        except ValueError as exc:
            ref, failed = None, exc
    if any("NaN" in w for w in parse_warnings):  # a NaN in the file (even one MuJoCo took as "not given"
        where = stated_nan(path)                # or one it failed on): named first
        raise _err(path, where or f"holds a NaN (MuJoCo: {parse_warnings[0]})")
    if failed is not None:
        raise _err(path, f"does not compile: {failed}")
    try:
        check_finite(ref)  # NaN or inf anywhere in the compiled model: one line naming the element
    except ValueError as exc:
        raise _err(path, str(exc)) from None

    # ---- joints
    all_names = [ref.joint(j).name for j in range(ref.njnt)]
    movable = [ref.joint(j).name for j in range(ref.njnt) if ref.jnt_type[j] in (_HINGE, _SLIDE)]
    if joints is None:  # every hinge and slide but the URDF's mimic joints (they follow another)
        chosen = [name for name in movable if name not in mimics]
    else:
        chosen = [str(j) for j in joints]
    if not chosen:
        raise _err(path, "no hinge or slide joint to actuate", "joints")
    if len(set(chosen)) != len(chosen):
        raise _err(path, f"joints {chosen}: a joint is listed twice", "joints")

    def index(name: str, role: str, cannot: str) -> int:
        """The id of the hinge or slide joint ``name`` (``role``: "joint" or "lock")."""
        param = "joints" if role == "joint" else f"lock.{name}"
        if name not in all_names or not name:
            raise _err(path, f"{role} '{name}': not in the file; joints: {', '.join(movable)}", param)
        j = all_names.index(name)
        if ref.jnt_type[j] not in (_HINGE, _SLIDE):
            raise _err(path, f"{role} '{name}': a {_JTYPE[int(ref.jnt_type[j])]} joint cannot be {cannot}", param)
        if urdf and "inverted" in urdf_lim.get(name, {}):
            lo, hi = urdf_lim[name]["inverted"]
            raise _err(path, f"joint '{name}': its URDF <limit> is inverted: lower = {lo:g} > upper = {hi:g}")
        if not urdf and ref.jnt_range[j, 0] > ref.jnt_range[j, 1]:  # MuJoCo ignores such a range
            lo, hi = ref.jnt_range[j]
            raise _err(path, f"joint '{name}': its range is inverted: {lo:g} > {hi:g}")
        return j

    ids = [index(name, "joint", "actuated (hinge or slide only)") for name in chosen]
    for name in chosen:
        if name in mimics:
            raise _err(path, f"joint '{name}': mimics '{mimics[name]}' (URDF <mimic>): it cannot be actuated "
                             "on its own; leave it out (welded) or lock it", "joints")
    if ids != sorted(ids):
        tree = [all_names[j] for j in sorted(ids)]
        raise _err(path, f"joints {chosen}: not base to tip; the file's tree order is {tree}", "joints")
    for name in lock:
        if name in chosen:
            raise _err(path, f"lock '{name}': is one of the chosen joints", f"lock.{name}")
        j = index(name, "lock", "locked at one value")
        unit = "rad" if ref.jnt_type[j] == _HINGE else "m"
        value = lock[name]
        if not np.isfinite(value):
            raise _err(path, f"lock '{name}': {value} is not finite", f"lock.{name}")
        if ref.jnt_limited[j]:
            lo, hi = (float(x) for x in ref.jnt_range[j])
            if not lo - 1e-9 <= value <= hi + 1e-9:
                raise _err(path, f"lock '{name}': {value:g} {unit} is outside the joint's range "
                                 f"[{lo:.6g}, {hi:.6g}] {unit}", f"lock.{name}")
    chain_bodies = {b for j in ids for b in chain_ancestors(ref, int(ref.jnt_bodyid[j]))}
    for j in range(ref.njnt):
        if ref.jnt_type[j] == _FREE and int(ref.jnt_bodyid[j]) in chain_bodies:
            raise _err(path, f"joint '{all_names[j] or '#' + str(j)}' (free, body "
                             f"'{ref.body(int(ref.jnt_bodyid[j])).name}'): floating base not supported")

    # ---- limits (from the reference model and the URDF's <limit>)
    n = len(ids)
    lim = ArmLimits(*(np.full(n, np.nan) for _ in range(4)), sources={})
    act_of_joint: dict[int, int] = {}
    for a in range(ref.nu):
        if ref.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            act_of_joint.setdefault(int(ref.actuator_trnid[a, 0]), a)
    src_q, src_qd, src_tau = set(), set(), set()
    for i, j in enumerate(ids):
        name = all_names[j]
        if urdf:
            u = urdf_lim.get(name, {})
            if "lower" in u and "upper" in u:
                lim.q_lo[i], lim.q_hi[i] = u["lower"], u["upper"]
                src_q.add("URDF <limit lower/upper>")
            if "velocity" in u and u["velocity"] > 0:
                lim.qd_max[i] = u["velocity"]
                src_qd.add("URDF <limit velocity>")
            if "effort" in u and u["effort"] > 0:
                lim.tau_max[i] = u["effort"]
                src_tau.add("URDF <limit effort>")
            continue
        if ref.jnt_limited[j]:
            lim.q_lo[i], lim.q_hi[i] = ref.jnt_range[j]
            src_q.add("MJCF joint range")
        if ref.jnt_actfrclimited[j]:
            lim.tau_max[i] = float(np.max(np.abs(ref.jnt_actfrcrange[j])))
            src_tau.add("MJCF joint actuatorfrcrange")
        elif j in act_of_joint:
            a = act_of_joint[j]
            gear = abs(float(ref.actuator_gear[a, 0]))
            if ref.actuator_forcelimited[a]:
                lim.tau_max[i] = gear * float(np.max(np.abs(ref.actuator_forcerange[a])))
                src_tau.add("MJCF actuator forcerange x gear")
            elif (ref.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
                  and ref.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED and ref.actuator_ctrllimited[a]):
                lim.tau_max[i] = gear * abs(float(ref.actuator_gainprm[a, 0])) * float(
                    np.max(np.abs(ref.actuator_ctrlrange[a])))
                src_tau.add("MJCF motor ctrlrange x gain x gear")
    none = "none in the file"
    lim.sources = {"q": ", ".join(sorted(src_q)) or none, "qd": ", ".join(sorted(src_qd)) or none,
                   "tau": ", ".join(sorted(src_tau)) or none}

    # ---- keyframes (read before anything is deleted)
    qadr = [int(ref.jnt_qposadr[j]) for j in ids]
    vadr = [int(ref.jnt_dofadr[j]) for j in ids]
    keys = []
    for k in range(ref.nkey):
        keys.append((ref.key(k).name, ref.key_qpos[k, qadr].copy(), ref.key_qvel[k, vadr].copy(),
                     float(ref.key_time[k])))

    # ---- remove / lock every other joint
    removed_j, locked_j = [], []
    spec_joints = by_id(spec.joints, ref.njnt, path, "joint")
    for j in range(ref.njnt):
        if j in ids:
            continue
        name = all_names[j] or f"#{j}"
        sj = spec_joints[j]
        if name in lock:
            if any(int(ref.jnt_bodyid[k]) == int(ref.jnt_bodyid[j]) for k in range(ref.njnt) if k != j):
                raise _err(path, f"lock '{name}': its body shares joints with others; cannot be locked",
                           f"lock.{name}")
            lock_body(sj.parent, ref, j, lock[name])
            locked_j.append(f"{name}={lock[name]:g}")
        else:
            removed_j.append(f"{name} ({_JTYPE.get(int(ref.jnt_type[j]), '?')})")
        spec.delete(sj)
    if removed_j:
        report.append(f"removed {len(removed_j)} joint(s), bodies welded at the reference position: "
                      + ", ".join(removed_j))
    if locked_j:
        report.append("locked joint(s) (removed, body placed at the value): " + ", ".join(locked_j))
    removed_ids = {j for j in range(ref.njnt) if j not in ids}

    # ---- equalities, tendons, actuators, sensors
    eqs = by_id(spec.equalities, ref.neq, path, "equality")
    if eqs:
        desc = [f"{ref.eq(i).name or '#' + str(i)} ({mujoco.mjtEq(int(ref.eq_type[i])).name[5:].lower()})"
                for i in range(ref.neq)]
        for e in eqs:
            spec.delete(e)
        report.append(f"dropped {len(eqs)} equality constraint(s) (the arm is an open chain): "
                      + ", ".join(desc))
    dropped_t = []
    tendons = by_id(spec.tendons, ref.ntendon, path, "tendon")
    for t in range(ref.ntendon):
        adr, num = int(ref.tendon_adr[t]), int(ref.tendon_num[t])
        wr = range(adr, adr + num)
        if any(ref.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT and int(ref.wrap_objid[w]) in removed_ids
               for w in wr):
            dropped_t.append(t)
    for t in dropped_t:
        spec.delete(tendons[t])
    if dropped_t:
        report.append(f"dropped {len(dropped_t)} tendon(s) over removed joints: "
                      + ", ".join(ref.tendon(t).name or f"#{t}" for t in dropped_t))
    acts = list(spec.actuators)
    if acts:
        kinds: dict[str, int] = {}
        for a in range(ref.nu):
            kind = _ACTUATOR_KIND.get(int(ref.actuator_biastype[a]), "general")
            if ref.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED:
                kind = "general"
            gear = float(ref.actuator_gear[a, 0])
            label = f"{kind}" + (f" gear {gear:g}" if gear != 1 else "")
            kinds[label] = kinds.get(label, 0) + 1
        for act in acts:
            spec.delete(act)
        report.append(f"replaced {len(acts)} actuator(s) ("
                      + ", ".join(f"{c} {k}" for k, c in sorted(kinds.items()))
                      + f") by {n} torque motor(s), gear 1")
    dropped_s = []
    sensors = by_id(spec.sensors, ref.nsensor, path, "sensor")
    removed_t = set(dropped_t)
    for s in range(ref.nsensor):
        ot, oid = int(ref.sensor_objtype[s]), int(ref.sensor_objid[s])
        if ((ot == mujoco.mjtObj.mjOBJ_JOINT and oid in removed_ids) or ot == mujoco.mjtObj.mjOBJ_ACTUATOR
                or (ot == mujoco.mjtObj.mjOBJ_TENDON and oid in removed_t)):
            dropped_s.append(s)
    for s in dropped_s:
        spec.delete(sensors[s])
    if dropped_s:
        report.append(f"dropped {len(dropped_s)} sensor(s) of removed elements: "
                      + ", ".join(ref.sensor(s).name or f"#{s}" for s in dropped_s))

    # ---- chosen joints: friction loss, actuator force range; motors
    fl, afr = [], []
    for j in ids:
        sj = spec.joint(all_names[j])
        if sj.frictionloss != 0:
            fl.append(f"{all_names[j]} {sj.frictionloss:g}")
            sj.frictionloss = 0.0
        if ref.jnt_actfrclimited[j]:
            afr.append(all_names[j])
        sj.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
    if fl:
        report.append("joint friction loss set to 0: " + ", ".join(fl))
    if afr:
        report.append(f"removed the actuatorfrcrange of {len(afr)} joint(s) (kept as tau_max; the "
                      "motors' ctrlrange bounds the torque)")
    add_motors(spec, [all_names[j] for j in ids], [f"{all_names[j]}_motor" for j in ids])

    # ---- keyframes
    for k in list(spec.keys):
        spec.delete(k)
    lo = np.where(ref.jnt_limited[ids], ref.jnt_range[ids, 0], -np.inf)
    hi = np.where(ref.jnt_limited[ids], ref.jnt_range[ids, 1], np.inf)
    names_k = [k[0] for k in keys]
    if "home" not in names_k:
        if keys:
            first = keys[0]
            keys.insert(0, ("home", first[1], first[2], first[3]))
            report.append(f"home keyframe: the file's first keyframe '{first[0] or '#0'}'")
        elif home is not None:
            if len(home) != n:
                raise _err(path, f"home: {len(home)} values for {n} joints")
            keys.insert(0, ("home", np.asarray(home, float), np.zeros(n), 0.0))
            report.append("home keyframe: q = " + ", ".join(f"{x:g}" for x in home) + " (given)")
        else:
            keys.insert(0, ("home", np.clip(np.zeros(n), lo, hi), np.zeros(n), 0.0))
            report.append("home keyframe: q = 0 clamped into the joint ranges")
    for name, qpos, qvel, time in keys:
        key = spec.add_key()
        key.name = name
        key.qpos = [float(x) for x in qpos]
        key.qvel = [float(x) for x in qvel]
        key.time = time

    # ---- options, contacts, scene
    if not urdf and spec.option.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        report.append("integrator RK4 replaced by Euler (the plant does not support RK4)")
    if urdf:
        spec.option.timestep = 0.001
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    if not contacts:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        for g in spec.geoms:
            g.contype = 0
            g.conaffinity = 0
    spec.modelname = spec.modelname or path.stem
    try:
        model = spec.compile()
    except ValueError as exc:
        raise _err(path, f"does not compile after import: {exc}") from None
    derived = explicit_inertias(spec, model, path)
    if derived:
        report.append(f"{derived} body inertia(s) computed from geoms written as explicit inertials "
                      "(so that mass scaling applies to them)")
    add_scene(spec, **{**auto_view(model), "contacts": contacts, **scene})
    try:
        model = spec.compile()
        check_arm(model)
    except ValueError as exc:
        raise _err(path, f"imported arm: {exc}") from None
    report.insert(0, f"{path.name}: {n} joint(s) {', '.join(chosen)}; limits q: {lim.sources['q']}, "
                     f"qd: {lim.sources['qd']}, tau: {lim.sources['tau']}")
    for message in parse_warnings:  # the file is good: MuJoCo's word on it is passed on
        report.append(f"MuJoCo warned while reading the file: {message}")
        log_mujoco_warning(message)
    return spec, lim, report


def add_armature(spec: mujoco.MjSpec, armature: float) -> None:
    """Add ``armature`` (kg m^2, or kg for slides) to every joint of an imported arm."""
    if armature:
        for j in spec.joints:
            j.armature = j.armature + armature


class FileArmParams(StrictModel):
    """``[model.params]`` of an arm imported from a file (see :func:`load_arm`)."""

    file: str  # an MJCF (.xml) or URDF (.urdf) file
    joints: list[str] | None = None  # the actuated chain, base to tip (default: every hinge/slide)
    lock: dict[str, float] = {}  # other joints held at these values (rad or m); the rest are welded
    armature: NonNegativeFloat = 0.0  # kg m^2, added to every chosen joint
    contacts: bool = False


def _load_file_arm(p: FileArmParams):
    """:func:`load_arm` for ``[model.params]``: its errors name the key (``model.params.file``,
    ``model.params.joints``, ``model.params.lock.<joint>``)."""
    from blf_mujoco.errors import ConfigValueError

    try:
        return load_arm(p.file, p.joints, p.lock, p.contacts)
    except ArmFileError as exc:
        raise ConfigValueError(f"model.params.{exc.param}", str(exc)) from None
    except ValueError as exc:  # file not found
        raise ConfigValueError("model.params.file", str(exc)) from None


def build_file_arm(p: FileArmParams) -> mujoco.MjSpec:
    spec = _load_file_arm(p)[0]
    add_armature(spec, p.armature)
    return spec


def file_arm_limits(p: FileArmParams) -> dict[str, np.ndarray]:
    return _load_file_arm(p)[1].as_dict()

