"""Import an arm from any MJCF (``.xml``) or URDF (``.urdf``) file.

:func:`load_arm` turns a robot file into a spec that follows the arm conventions of
:func:`blf_mujoco.arms.check_arm` (hinge/slide joints only, nq = nv = njnt = nu, one torque motor
per joint with gear 1, in joint order):

1. URDF only: ``package://NAME/...`` mesh paths are resolved against the installed
   example-robot-data (``NAME == "example-robot-data"`` or a ``NAME`` folder of its ``robots``),
   then against the URDF's own folders (a parent folder called ``NAME``); relative paths against
   the URDF's folder; ``<mimic>`` couplings are removed (a mimic joint follows another: it is
   left out of the default chain, welded like any removed joint, and refused in ``joints``);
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
   named ``<joint>_motor``; :func:`arms.compile_plant` sets ctrlrange = tau_d). Equality
   constraints, tendons that wrap removed joints and sensors of removed elements are deleted: the
   arm is an open chain of independent joints. Joint friction loss is set to 0 and the joints'
   ``actuatorfrcrange`` is removed (recorded in :class:`ArmLimits`; the motors' ctrlrange is the
   only torque bound, so the applied torque is the commanded one).
5. Contacts are disabled unless ``contacts`` is true; a light, a ``side`` camera and a floor are
   added when the file has none; RK4 becomes Euler (the plant does not support RK4); URDFs get
   timestep 1 ms and Euler, like :mod:`blf_mujoco.robots`.
6. Every body's compiled mass and inertia is written into the spec as an explicit inertial (also
   those MuJoCo derives from geoms), so :func:`arms.scale_masses` (``[nominal] mass_scale``)
   scales all of them.
7. Every keyframe is restricted to the chosen joints (qpos, qvel; ctrl and act cleared); a ``home``
   keyframe is kept: the file's ``home``, else its first keyframe, else q = 0 clamped into the
   joint ranges.

Every number of the file and of the model compiled from it must be finite (a NaN MuJoCo would
take as "not given", e.g. a geom's mass, too): else one line names the element. MuJoCo's warnings
while it reads the file are passed on (logger ``mujoco``, and the report) only once the file is
accepted. Everything that cannot be honoured raises ``ValueError`` (:class:`ArmFileError`, with
the ``[model.params]`` key it concerns) with one line naming the file and the element.
:func:`erd_arms` lists the fixed-base arms of the installed example-robot-data.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from blf_mujoco.schema import NonNegativeFloat, StrictModel

READABLE_MESHES = (".stl", ".obj", ".msh")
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


def _one_line(text: str) -> str:
    return "; ".join(s.strip() for s in str(text).splitlines() if s.strip())


class ArmFileError(ValueError):
    """A one-line import error naming the file and the element; ``param`` is the ``[model.params]``
    key it concerns (``file``, ``joints`` or ``lock.<joint>``)."""

    def __init__(self, message: str, param: str = "file"):
        super().__init__(message)
        self.param = param


def _err(path: Path, msg: str, param: str = "file") -> ArmFileError:
    return ArmFileError(_one_line(f"{path.name}: {msg}"), param)


def _finite(value: str, what: str, path: Path) -> float:
    try:
        x = float(value)
    except ValueError:
        raise _err(path, f"{what} is not a number ({value!r})") from None
    if not np.isfinite(x):
        raise _err(path, f"{what} is not finite ({value!r})")
    return x


# ---------------------------------------------------------------------------------------------
# URDF preprocessing


def _erd_root() -> Path | None:
    try:
        from blf_mujoco.robots import package_root

        return package_root()
    except Exception:  # noqa: BLE001 - the package is optional for non-erd files
        return None


def _resolve_urdf_path(fn: str, urdf: Path) -> Path:
    if fn.startswith("file://"):
        fn = fn[len("file://"):]
    if fn.startswith("package://"):
        pkg, _, rest = fn[len("package://"):].partition("/")
        candidates = []
        erd = _erd_root()
        if erd is not None:
            candidates += [erd / rest] if pkg == "example-robot-data" else [erd / "robots" / pkg / rest]
        candidates += [p / rest for p in urdf.resolve().parents if p.name == pkg]
        candidates += [urdf.parent / rest, urdf.parent.parent / rest]
        for c in candidates:
            if c.is_file():
                return c
        return candidates[0] if candidates else urdf.parent / rest
    p = Path(fn)
    return p if p.is_absolute() else urdf.parent / p


def _urdf_limits(root: ET.Element, path: Path) -> dict[str, dict[str, float]]:
    """Per joint, its ``<limit>`` numbers (each finite, else an error naming the joint); a range
    with lower >= upper is no range, and an inverted one (lower > upper) is kept as ``inverted``
    (a chosen or locked joint with one is refused)."""
    out = {}
    for j in root.findall("joint"):
        lim = j.find("limit")
        vals = {}
        if lim is not None:
            for k in ("lower", "upper", "velocity", "effort"):
                if lim.get(k) is not None:
                    vals[k] = _finite(lim.get(k), f"joint '{j.get('name')}': <limit {k}>", path)
        if j.get("type") == "continuous" or vals.get("lower", 0.0) >= vals.get("upper", 1.0):
            if j.get("type") != "continuous" and "lower" in vals and "upper" in vals and vals["lower"] > vals["upper"]:
                vals["inverted"] = (vals["lower"], vals["upper"])
            vals.pop("lower", None)  # no range (MuJoCo, too, ignores lower >= upper)
            vals.pop("upper", None)
        out[j.get("name")] = vals
    return out


#: Attributes that hold names or paths, never numbers (a joint may be called "nan").
_NAME_ATTRIBUTES = {"name", "class", "childclass", "file", "filename", "meshdir", "texturedir", "assetdir",
                    "model", "prefix", "joint", "joint1", "joint2", "body", "body1", "body2", "site", "mesh",
                    "material", "texture", "hfield", "tendon", "actuator", "target", "objname", "refname",
                    "link", "type", "parent", "child", "content_type"}


def _stated_nan(path: Path) -> str | None:
    """The first element of the file (MJCF or URDF) with an attribute holding NaN, as
    ``tag 'name': attribute is not finite ('nan')``, or None. MuJoCo only warns about a NaN it
    reads (and takes some, a geom's mass, as "not given"): this says where it is."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None

    def walk(el: ET.Element, owner: str) -> str | None:
        here = f"{el.tag} '{el.get('name')}'" if el.get("name") else el.tag + (f" in {owner}" if owner else "")
        for key, value in el.attrib.items():
            if key in _NAME_ATTRIBUTES:
                continue
            if any(tok.lower().lstrip("+-") == "nan" for tok in value.split()):
                return f"{here}: {key} is not finite ({value!r})"
        label = (f"{el.tag} '{el.get('name')}'" if el.get("name") else
                 f"default class '{el.get('class')}'" if el.tag == "default" and el.get("class") else owner)
        for child in el:
            found = walk(child, label)
            if found:
                return found
        return None

    return walk(root, "")


def _mimic_joints(root: ET.Element) -> dict[str, str]:
    """URDF joints that follow another through ``<mimic joint=...>``: name -> the joint followed."""
    return {j.get("name"): j.find("mimic").get("joint", "?") for j in root.findall("joint")
            if j.find("mimic") is not None}


def _prepare_urdf(path: Path, report: list[str]) -> tuple[str, dict[str, dict[str, float]], dict[str, str]]:
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise _err(path, f"does not parse: {exc}") from None
    if root.tag != "robot":
        raise _err(path, f"root element <{root.tag}>, expected <robot>")
    limits = _urdf_limits(root, path)
    mimics = _mimic_joints(root)
    dropped: dict[str, int] = {}
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for el in list(link.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                fn = mesh.get("filename", "")
                full = _resolve_urdf_path(fn, path)
                if full.suffix.lower() not in READABLE_MESHES:
                    link.remove(el)
                    key = f"{kind} {full.suffix.lower() or '(no extension)'}"
                    dropped[key] = dropped.get(key, 0) + 1
                    continue
                if not full.is_file():
                    raise _err(path, f"link '{link.get('name')}' {kind} mesh '{fn}': file not found")
                mesh.set("filename", str(full.resolve()))
    for key, count in sorted(dropped.items()):
        report.append(f"dropped {count} {key.split()[0]} mesh(es) MuJoCo cannot read ({key.split()[1]})")
    empty = []
    for joint in root.findall("joint"):
        lim = joint.find("limit")
        if joint.get("type") == "revolute" and lim is not None and \
                float(lim.get("lower", 0)) >= float(lim.get("upper", 0)):  # numbers: checked by _urdf_limits
            joint.set("type", "continuous")  # MuJoCo ignores such a range too (with a warning)
            empty.append(joint.get("name"))
    if empty:
        report.append("revolute joint(s) with lower >= upper made unlimited: " + ", ".join(empty))
    mimic = []
    for joint in root.findall("joint"):
        m = joint.find("mimic")
        if m is not None:
            joint.remove(m)
            mimic.append(f"{joint.get('name')} (mimics {m.get('joint')})")
    if mimic:
        report.append("removed <mimic> couplings: " + ", ".join(mimic))
    ext = root.find("mujoco")
    if ext is None:
        ext = ET.SubElement(root, "mujoco")
    comp = ext.find("compiler")
    if comp is None:
        comp = ET.SubElement(ext, "compiler")
    comp.attrib.update(strippath="false", discardvisual="false", fusestatic="false",
                       balanceinertia="false", angle="radian")
    return ET.tostring(root, encoding="unicode"), limits, mimics


# ---------------------------------------------------------------------------------------------
# MJCF meshes


def _drop_unreadable_meshes(spec: mujoco.MjSpec, path: Path, report: list[str]) -> None:
    base = Path(spec.modelfiledir) if spec.modelfiledir else path.parent
    meshdir = Path(spec.meshdir) if spec.meshdir else Path()
    if not meshdir.is_absolute():
        meshdir = base / meshdir
    drop = []
    for mesh in spec.meshes:
        if not mesh.file:
            continue
        full = Path(mesh.file) if Path(mesh.file).is_absolute() else meshdir / mesh.file
        if full.suffix.lower() not in READABLE_MESHES:
            drop.append(mesh)
        elif not full.is_file():
            raise _err(path, f"mesh '{mesh.name or mesh.file}' ({mesh.file}): file not found in {meshdir}")
    if not drop:
        return
    names = {m.name for m in drop}
    geoms = [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in names]
    for g in geoms:
        spec.delete(g)
    for m in drop:
        spec.delete(m)
    report.append(f"dropped {len(drop)} mesh(es) MuJoCo cannot read "
                  f"({', '.join(sorted({Path(m.file).suffix for m in drop}))}) and their {len(geoms)} geom(s)")


# ---------------------------------------------------------------------------------------------
# helpers on the reference (unmodified) model


def _ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    while body > 0:
        out.append(body)
        body = int(model.body_parentid[body])
    return out


def _quat_mul(a, b) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def _lock_body(spec_body, model: mujoco.MjModel, j: int, value: float) -> None:
    """Place the joint's body at joint value ``value`` (the joint is deleted afterwards)."""
    b = int(model.jnt_bodyid[j])
    P = model.body_pos[b].copy()
    Q = model.body_quat[b].copy()
    delta = value - float(model.qpos0[model.jnt_qposadr[j]])
    axis = model.jnt_axis[j].copy()
    if model.jnt_type[j] == _HINGE:
        c = model.jnt_pos[j].copy()
        Rd = np.zeros(4)
        mujoco.mju_axisAngle2Quat(Rd, axis, delta)
        rc = np.zeros(3)
        mujoco.mju_rotVecQuat(rc, c, Rd)
        shift = np.zeros(3)
        mujoco.mju_rotVecQuat(shift, c - rc, Q)
        P = P + shift
        Q = _quat_mul(Q, Rd)
    else:
        shift = np.zeros(3)
        mujoco.mju_rotVecQuat(shift, axis * delta, Q)
        P = P + shift
    spec_body.pos = P
    spec_body.quat = Q
    spec_body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT


def _by_id(elements, count: int, path: Path, kind: str) -> list:
    """Spec elements ordered by their id in the last compiled model."""
    out = [None] * count
    for el in elements:
        if 0 <= el.id < count:
            out[el.id] = el
    if any(el is None for el in out):
        raise _err(path, f"cannot match the spec's {kind} elements to the compiled model")
    return out


def _explicit_inertias(spec: mujoco.MjSpec, model: mujoco.MjModel, path: Path) -> int:
    """Write every body's compiled mass and inertia into the spec (geom-derived ones included), so
    that :func:`arms.scale_masses` scales all of them. Returns how many were derived from geoms."""
    bodies = _by_id(spec.bodies, model.nbody, path, "body")
    derived = 0
    for b in range(1, model.nbody):
        body = bodies[b]
        if model.body_mass[b] <= 0:
            continue
        derived += not body.explicitinertial
        body.mass = float(model.body_mass[b])
        body.ipos = model.body_ipos[b].copy()
        body.iquat = model.body_iquat[b].copy()
        body.ialt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        body.inertia = model.body_inertia[b].copy()
        body.fullinertia = [np.nan] * 6
        body.explicitinertial = True
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    return derived


def _add_scene(spec: mujoco.MjSpec, model: mujoco.MjModel, contacts: bool) -> None:
    from blf_mujoco.robots import look_at

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pts = data.xpos[1:] if model.nbody > 1 else np.zeros((1, 3))
    centre = pts.mean(axis=0)
    reach = max(0.3, float(np.max(np.linalg.norm(pts - pts[0], axis=1))) if len(pts) else 0.3)
    world = spec.worldbody
    if not list(spec.lights):
        light = world.add_light()
        light.name = "key"
        light.pos = [0.5, -1.5, 2.5]
        light.dir = [-0.2, 0.5, -1.0]
    if "side" not in [c.name for c in spec.cameras]:
        cam = world.add_camera()
        cam.name = "side"
        target = [float(centre[0]), float(centre[1]), float(max(centre[2], 0.0))]
        cam.pos = [target[0] + 1.5 * reach, target[1] - 1.5 * reach, target[2] + 0.8 * reach]
        cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        cam.alt.xyaxes = look_at(cam.pos, target)
    if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.geoms):
        floor = world.add_geom()
        floor.name = "floor"
        floor.type = mujoco.mjtGeom.mjGEOM_PLANE
        floor.size = [max(2.0, 3 * reach), max(2.0, 3 * reach), 0.05]
        floor.pos = [0.0, 0.0, min(0.0, float(pts[:, 2].min()))]
        floor.rgba = [0.85, 0.85, 0.85, 1.0]
        floor.contype = 1 if contacts else 0
        floor.conaffinity = 1 if contacts else 0
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, 1280)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, 720)


# ---------------------------------------------------------------------------------------------


def load_arm(path: str | Path, joints: Sequence[str] | None = None, lock: Mapping[str, float] | None = None,
             contacts: bool = False) -> tuple[mujoco.MjSpec, ArmLimits, list[str]]:
    """An arm from any MJCF (.xml) or URDF (.urdf) file: the spec (ready for arms.compile_plant /
    compile_nominal), its limits, and the report lines (what was removed, locked or replaced)."""
    path = Path(path)
    lock = {str(k): float(v) for k, v in (lock or {}).items()}
    report: list[str] = []
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    suffix = path.suffix.lower()
    urdf = suffix == ".urdf"
    if suffix not in (".urdf", ".xml", ".mjcf"):
        raise _err(path, f"unknown file type '{path.suffix}' (expected .xml or .urdf)")
    from blf_mujoco import arms

    mimics: dict[str, str] = {}
    # MuJoCo's warnings while it reads the file (e.g. "XML contains a 'NaN'") are kept until the
    # file is known to be good: a refused file is the one line of its error.
    with arms.mujoco_warnings_captured() as parse_warnings:
        try:
            if urdf:
                text, urdf_lim, mimics = _prepare_urdf(path, report)
                spec = mujoco.MjSpec.from_string(text)
                spec.modelname = spec.modelname or path.stem
            else:
                spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as exc:
            if str(exc).startswith(path.name + ":"):
                raise
            raise _err(path, f"does not parse: {exc}") from None
        if not urdf:
            _drop_unreadable_meshes(spec, path, report)
        try:
            ref, failed = spec.compile(), None
        except ValueError as exc:
            ref, failed = None, exc
    if any("NaN" in w for w in parse_warnings):  # a NaN in the file (even one MuJoCo took as "not given"
        where = _stated_nan(path)                # or one it failed on): named first
        raise _err(path, where or f"holds a NaN (MuJoCo: {parse_warnings[0]})")
    if failed is not None:
        raise _err(path, f"does not compile: {failed}")
    try:
        arms.check_finite(ref)  # NaN or inf anywhere in the compiled model: one line naming the element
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
    chain_bodies = {b for j in ids for b in _ancestors(ref, int(ref.jnt_bodyid[j]))}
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
    spec_joints = _by_id(spec.joints, ref.njnt, path, "joint")
    for j in range(ref.njnt):
        if j in ids:
            continue
        name = all_names[j] or f"#{j}"
        sj = spec_joints[j]
        if name in lock:
            if any(int(ref.jnt_bodyid[k]) == int(ref.jnt_bodyid[j]) for k in range(ref.njnt) if k != j):
                raise _err(path, f"lock '{name}': its body shares joints with others; cannot be locked",
                           f"lock.{name}")
            _lock_body(sj.parent, ref, j, lock[name])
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
    eqs = _by_id(spec.equalities, ref.neq, path, "equality")
    if eqs:
        desc = [f"{ref.eq(i).name or '#' + str(i)} ({mujoco.mjtEq(int(ref.eq_type[i])).name[5:].lower()})"
                for i in range(ref.neq)]
        for e in eqs:
            spec.delete(e)
        report.append(f"dropped {len(eqs)} equality constraint(s) (the arm is an open chain): "
                      + ", ".join(desc))
    dropped_t = []
    tendons = _by_id(spec.tendons, ref.ntendon, path, "tendon")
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
    sensors = _by_id(spec.sensors, ref.nsensor, path, "sensor")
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
    for j in ids:
        act = spec.add_actuator()
        act.name = f"{all_names[j]}_motor"
        act.set_to_motor()
        act.target = all_names[j]
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [1, 0, 0, 0, 0, 0]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-1.0, 1.0]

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
    derived = _explicit_inertias(spec, model, path)
    if derived:
        report.append(f"{derived} body inertia(s) computed from geoms written as explicit inertials "
                      "(so that mass scaling applies to them)")
    _add_scene(spec, model, contacts)
    try:
        model = spec.compile()
        arms.check_arm(model)
    except ValueError as exc:
        raise _err(path, f"imported arm: {exc}") from None
    report.insert(0, f"{path.name}: {n} joint(s) {', '.join(chosen)}; limits q: {lim.sources['q']}, "
                     f"qd: {lim.sources['qd']}, tau: {lim.sources['tau']}")
    for message in parse_warnings:  # the file is good: MuJoCo's word on it is passed on
        report.append(f"MuJoCo warned while reading the file: {message}")
        arms.log_mujoco_warning(message)
    return spec, lim, report


# ---------------------------------------------------------------------------------------------
# example-robot-data

#: example-robot-data folders of robots whose base is not fixed, though their URDF holds a serial
#: chain: aerial manipulators (the arm hangs under a drone).
FLOATING_PLATFORMS = ("borinot_description", "hextilt_description", "iris_description", "hector_description")
_GRIPPER = re.compile(r"finger|gripper|hand|thumb", re.IGNORECASE)


def _erd_chain(urdf: Path) -> list[str] | None:
    """The arm joints of a URDF, or None when it is not a fixed-base serial arm."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return None
    js = root.findall("joint")
    child_of = {}
    by_parent: dict[str, list] = {}
    for j in js:
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            return None
        child_of[c.get("link")] = j
        by_parent.setdefault(p.get("link"), []).append(j)
    links = [lk.get("name") for lk in root.findall("link")]
    roots = [lk for lk in links if lk not in child_of]
    if len(roots) != 1:
        return None
    if any(j.get("type") in ("floating", "planar") for j in js):
        return None
    chain = []

    def gripper(j) -> bool:
        return bool(_GRIPPER.search(j.get("name", ""))) or j.find("mimic") is not None

    # Walk the tree; every movable non-gripper joint must lie on one path (no branching).
    def walk(link: str) -> bool:
        branches = []
        for j in by_parent.get(link, []):
            if gripper(j):
                continue  # the gripper subtree is left out
            stack = [j]
            movable = False
            while stack:
                k = stack.pop()
                if k.get("type") != "fixed" and not gripper(k):
                    movable = True
                    break
                stack += [x for x in by_parent.get(k.find("child").get("link"), []) if not gripper(x)]
            if movable:
                branches.append(j)
        if len(branches) > 1:
            return False
        if not branches:
            return True
        j = branches[0]
        if j.get("type") != "fixed":
            chain.append(j.get("name"))
        return walk(j.find("child").get("link"))

    if not walk(roots[0]) or len(chain) < 2:
        return None
    return chain


def erd_arms() -> dict[str, tuple[Path, list[str]]]:
    return {k: (p, list(c)) for k, (p, c) in _erd_arms().items()}


def build_erd(name: str, armature: float = 0.0, contacts: bool = False) -> mujoco.MjSpec:
    """A fresh spec of the example-robot-data arm ``name`` (a key of :func:`erd_arms`)."""
    path, chain = _erd_arms()[name]
    spec = load_arm(path, list(chain), contacts=contacts)[0]
    add_armature(spec, armature)
    return spec


def erd_limits(name: str) -> dict[str, np.ndarray]:
    """The URDF limits of the example-robot-data arm ``name`` (:meth:`ArmLimits.as_dict`)."""
    path, chain = _erd_arms()[name]
    return load_arm(path, list(chain))[1].as_dict()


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


@lru_cache(maxsize=1)
def _erd_arms() -> dict[str, tuple[Path, tuple[str, ...]]]:
    """Every fixed-base arm of the installed example-robot-data: name -> (URDF, arm joints).

    The rule: every ``*.urdf`` under the package's ``robots`` folder whose joints, once the gripper
    is left out (joints named ``finger``, ``gripper``, ``hand`` or ``thumb``, those with a
    ``<mimic>``, and everything below them), form a single serial chain of at least 2 movable
    joints from one root link: legged robots, humanoids, hands, mobile bases (wheels and arm
    branch off the base) and multi-arm robots have branching trees and are left out; aerial
    manipulators (:data:`FLOATING_PLATFORMS`) are left out by folder. The name is the file's stem,
    lower case. Empty when the package is not installed.
    """
    root = _erd_root()
    if root is None:
        return {}
    out = {}
    for urdf in sorted((root / "robots").rglob("*.urdf")):
        if urdf.relative_to(root / "robots").parts[0] in FLOATING_PLATFORMS:
            continue
        chain = _erd_chain(urdf)
        if chain is not None:
            out[urdf.stem.lower()] = (urdf, tuple(chain))
    return out
