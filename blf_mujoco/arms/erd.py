"""example-robot-data: its fixed-base arms found at load time (``erd_<urdf file>``), and the
shipped Panda, xArm7 and UR5, whose definitions are data (the table :data:`SHIPPED`) fed to the
importer (:func:`blf_mujoco.arms.importer.load_arm`).

Nothing of the package is copied into this repository. A shipped arm is the importer's arm of its
URDF with the entry's ``joints`` as the chain and its ``drop_links`` (the Panda's fingers) removed
before import, the ``side`` camera of the entry, a floor 2 m wide, light-grey geoms and a ``home``
keyframe at q = 0. Its limits are the URDF's ``<limit>`` of each joint (read by the importer).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from blf_mujoco.arms.importer import add_armature, load_arm
from blf_mujoco.arms.urdf import erd_root, package_root
from blf_mujoco.schema import NonNegativeFloat, StrictModel

__all__ = ["FLOATING_PLATFORMS", "SHIPPED", "RobotParams", "ShippedArm", "build_erd", "build_shipped", "erd_arms",
           "erd_limits", "package_root", "shipped_arms", "shipped_limits"]

_GREY = (0.75, 0.75, 0.78, 1.0)  # the shipped arms' geoms


class RobotParams(StrictModel):
    """Parameters of the example-robot-data arms."""

    armature: NonNegativeFloat = 0.0  # kg m^2, added to every arm joint (rotor inertia the URDF omits)
    contacts: bool = False  # collisions between links and with the floor (off: no contact forces)


@dataclass(frozen=True)
class ShippedArm:
    """One row of :data:`SHIPPED`."""

    name: str
    description: str
    urdf: str  # inside package_root()
    joints: tuple[str, ...]  # the n actuated joints, base to tip
    drop_links: tuple[str, ...]  # gripper links removed with their joints
    camera_pos: tuple[float, float, float]  # m
    camera_target: tuple[float, float, float]  # m

    def load(self, contacts: bool = False):
        """:func:`load_arm` of this entry: (spec, limits, report)."""
        return load_arm(package_root() / self.urdf, list(self.joints), contacts=contacts,
                        drop_links=self.drop_links, home=[0.0] * len(self.joints),
                        scene={"camera_pos": list(self.camera_pos), "camera_target": list(self.camera_target),
                               "floor_size": 2.0, "floor_z": 0.0, "geom_rgba": list(_GREY)})


#: The shipped arms: data fed to the importer, one row per arm (its name, description, URDF inside
#: example-robot-data, the n actuated joints base to tip, the gripper links dropped, the ``side``
#: camera's position and target in m). Their limits are each joint's URDF ``<limit>``.
SHIPPED = (
    ("panda", "Franka Panda (7 DOF) from example-robot-data, fingers removed",
     "robots/panda_description/urdf/panda.urdf", [f"panda_joint{i}" for i in range(1, 8)],
     ["panda_leftfinger", "panda_rightfinger"], [1.3, -1.3, 0.9], [0.0, 0.0, 0.45]),
    ("xarm7", "UFactory xArm7 (7 DOF) from example-robot-data",
     "robots/xarm_description/urdf/xarm7.urdf", [f"joint{i}" for i in range(1, 8)],
     [], [1.2, -1.2, 0.8], [0.0, 0.0, 0.4]),
    ("ur5", "Universal Robots UR5 (6 DOF) from example-robot-data",
     "robots/ur_description/urdf/ur5_robot.urdf",
     ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"],
     [], [1.3, -1.3, 0.8], [0.0, 0.0, 0.35]),
)


def shipped_arms() -> dict[str, ShippedArm]:
    """The rows of :data:`SHIPPED` by name, in order."""
    return {row[0]: ShippedArm(row[0], row[1], row[2], tuple(row[3]), tuple(row[4]), tuple(row[5]), tuple(row[6]))
            for row in SHIPPED}


def build_shipped(name: str, armature: float = 0.0, contacts: bool = False) -> mujoco.MjSpec:
    """A fresh spec of the shipped arm ``name`` (a key of :func:`shipped_arms`); ``armature`` (kg
    m^2) is added to every arm joint; ``contacts`` keeps collisions on (contact forces are not part
    of the ground truth f)."""
    spec = shipped_arms()[name].load(contacts)[0]
    add_armature(spec, armature)
    return spec


def shipped_limits(name: str) -> dict[str, np.ndarray]:
    """The URDF's per-joint limits of the shipped arm ``name``: lower, upper (rad), velocity
    (rad/s), effort (N m)."""
    return shipped_arms()[name].load()[1].as_dict()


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
    root = erd_root()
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
