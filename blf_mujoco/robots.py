"""Real arms from the installed ``example-robot-data`` package, built at load time.

Nothing of the package is copied into this repository. For each robot the URDF is read, then:

1. ``package://example-robot-data/...`` mesh paths are resolved to the installed files;
2. the gripper is removed: its links, the joints that carry them, and any ``<mimic>`` that couples
   them (the finger joints of Panda), so that the model has exactly the n arm joints;
3. visual meshes that MuJoCo cannot read (COLLADA ``.dae``) are dropped; the STL collision meshes
   remain as geoms, so every link is still drawn (MuJoCo reads STL, OBJ and MSH);
4. MuJoCo compiles the URDF (``<mujoco><compiler .../></mujoco>`` extension: keep visuals, absolute
   paths, no inertia balancing, no fusing of static bodies);
5. contacts are disabled (option flag) unless a scenario turns them on (``[model.params]
   contacts = true``), joint friction loss from
   the URDF is set to 0 (it would enter the dynamics through constraint forces, which the ground
   truth f = M^-1 (qfrc_passive - qfrc_bias) does not see; damping is kept), one ``<motor>`` with
   gear 1 is added per arm joint (ctrlrange set later from the scenario's tau_d), and a light, a
   camera named ``side`` and a ``home`` keyframe (q = 0) are added.

:func:`inertia_report` checks every body's inertia for physical plausibility; docs/models.md lists
what it finds (the UR5 wrist inertias of this package are implausible).
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

_READABLE_MESHES = (".stl", ".obj", ".msh")


@lru_cache(maxsize=1)
def package_root() -> Path:
    """The installed ``share/example-robot-data`` folder (raises if the package is missing)."""
    dist = importlib.metadata.distribution("example-robot-data")
    root = Path(dist.locate_file("cmeel.prefix/share/example-robot-data"))
    if not (root / "robots").is_dir():
        raise FileNotFoundError(f"example-robot-data files not found under {root}")
    return root


@dataclass(frozen=True)
class RobotDef:
    name: str
    urdf: str  # relative to package_root()
    arm_joints: tuple[str, ...]  # the n actuated joints, base to tip
    drop_links: tuple[str, ...]  # gripper links removed with their joints
    camera_pos: tuple[float, float, float]  # m, the "side" camera ...
    camera_target: tuple[float, float, float]  # m, ... looking at this point
    description: str
    #: Documented real limits used by the shipped scenarios: (q_lo, q_hi) rad, q'_max rad/s,
    #: tau_max N m per joint, from the URDF <limit> of each joint.


ROBOTS = {
    "panda": RobotDef(
        "panda", "robots/panda_description/urdf/panda.urdf",
        tuple(f"panda_joint{i}" for i in range(1, 8)),
        ("panda_leftfinger", "panda_rightfinger"),
        (1.3, -1.3, 0.9), (0.0, 0.0, 0.45),
        "Franka Emika Panda, 7 DOF, fingers removed"),
    "xarm7": RobotDef(
        "xarm7", "robots/xarm_description/urdf/xarm7.urdf",
        tuple(f"joint{i}" for i in range(1, 8)), (),
        (1.2, -1.2, 0.8), (0.0, 0.0, 0.4),
        "UFactory xArm7, 7 DOF"),
    "ur5": RobotDef(
        "ur5", "robots/ur_description/urdf/ur5_robot.urdf",
        ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
         "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"), (),
        (1.3, -1.3, 0.8), (0.0, 0.0, 0.35),
        "Universal Robots UR5, 6 DOF"),
}


def look_at(pos, target) -> list[float]:
    """MuJoCo camera ``xyaxes`` for a camera at ``pos`` looking at ``target`` with z up."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return [float(v) for v in np.concatenate([x, y])]


def urdf_limits(name: str) -> dict[str, np.ndarray]:
    """The URDF's per-joint limits of the arm joints: lower, upper (rad), velocity (rad/s), effort (N m)."""
    robot = ROBOTS[name]
    root = ET.parse(package_root() / robot.urdf).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    out = {k: [] for k in ("lower", "upper", "velocity", "effort")}
    for jn in robot.arm_joints:
        lim = joints[jn].find("limit")
        for k in out:
            out[k].append(float(lim.get(k)))
    return {k: np.array(v) for k, v in out.items()}


def prepared_urdf(name: str) -> str:
    """The URDF text after steps 1-4 of the module docstring."""
    robot = ROBOTS[name]
    root_dir = package_root()
    tree = ET.parse(root_dir / robot.urdf)
    root = tree.getroot()
    # 2. Remove the gripper: links, joints whose child (or parent) is removed, mimic couplings.
    drop = set(robot.drop_links)
    for link in list(root.findall("link")):
        if link.get("name") in drop:
            root.remove(link)
    for joint in list(root.findall("joint")):
        if joint.find("child").get("link") in drop or joint.find("parent").get("link") in drop:
            root.remove(joint)
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            joint.remove(mimic)
        dyn = joint.find("dynamics")
        if dyn is not None and "friction" in dyn.attrib:
            dyn.set("friction", "0")
    movable = [j.get("name") for j in root.findall("joint") if j.get("type") not in ("fixed",)]
    if tuple(movable) != robot.arm_joints:
        raise ValueError(f"{name}: movable joints {movable} != arm joints {list(robot.arm_joints)}")
    # 1 and 3. Resolve mesh paths; drop visuals MuJoCo cannot read.
    prefix = "package://example-robot-data/"
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for el in list(link.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                fn = mesh.get("filename")
                if fn.startswith(prefix):
                    fn = str(root_dir / fn[len(prefix):])
                    mesh.set("filename", fn)
                if not fn.lower().endswith(_READABLE_MESHES):
                    link.remove(el)
    # 4. MuJoCo's URDF extension.
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", strippath="false", discardvisual="false", fusestatic="false",
                  balanceinertia="false", angle="radian")
    return ET.tostring(root, encoding="unicode")


def build_spec(name: str, armature: float = 0.0, contacts: bool = False) -> mujoco.MjSpec:
    """A fresh MjSpec of the robot (steps 1-5); ``armature`` (kg m^2) is added to every arm joint;
    ``contacts`` keeps collisions on (the links' collision meshes with each other and the floor;
    MuJoCo excludes parent-child pairs). Contact forces are not part of the ground truth f."""
    robot = ROBOTS[name]
    spec = mujoco.MjSpec.from_string(prepared_urdf(name))
    spec.modelname = name
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    if not contacts:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    for geom in spec.geoms:
        if not contacts:
            geom.contype = 0
            geom.conaffinity = 0
        geom.rgba = [0.75, 0.75, 0.78, 1.0]
    for jn in robot.arm_joints:
        j = spec.joint(jn)
        j.frictionloss = 0.0
        j.armature = armature
        act = spec.add_actuator()
        act.name = f"motor_{jn}"
        act.target = jn
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [1, 0, 0, 0, 0, 0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-1.0, 1.0]
    world = spec.worldbody
    light = world.add_light()
    light.name = "key"
    light.pos = [0.5, -1.5, 2.5]
    light.dir = [-0.2, 0.5, -1.0]
    cam = world.add_camera()
    cam.name = "side"
    cam.pos = list(robot.camera_pos)
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = look_at(robot.camera_pos, robot.camera_target)
    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [2.0, 2.0, 0.05]
    floor.rgba = [0.85, 0.85, 0.85, 1.0]
    floor.contype = 1 if contacts else 0
    floor.conaffinity = 1 if contacts else 0
    key = spec.add_key()
    key.name = "home"
    key.qpos = [0.0] * len(robot.arm_joints)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    return spec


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
