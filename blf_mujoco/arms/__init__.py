"""Arms: the model registry, the arm conventions, and the routes by which an arm comes in.

=====================  ===========================================================================
``registry``           ModelEntry, MODELS, register_model, get_model, model_names
``conventions``        check_arm, check_finite, joint_limits, model_limits (cached), inertia_report
``compile``            compile_plant, compile_nominal, scale_masses, nominal_model (cached)
``scene``              the one scene builder (light, ``side`` camera, floor) and the motors
``serial``             the parametric serial arm (``serial_arm``)
``importer``           an arm from any MJCF or URDF file (``file``), with ``urdf`` and ``specedit``
``erd``                example-robot-data: every fixed-base arm (``erd_*``) and the shipped Panda,
                       xArm7 and UR5 (data: erd.SHIPPED) over the importer
``mjwarnings``         MuJoCo's warnings on the ``mujoco`` logger
=====================  ===========================================================================

Every arm model follows the same conventions (checked by :func:`check_arm`): only hinge (or
slide) joints, nq = nv = n, one ``<motor>`` per joint with gear 1 in joint order, every element
that the code reads looked up by name, every number of the compiled model finite. The modules
import each other downwards only (registry and conventions at the bottom, erd at the top); this
file imports them all and registers the shipped models.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco

from blf_mujoco import shipped
from blf_mujoco.arms.compile import INTEGRATORS, clear_compile_cache, compile_nominal, compile_plant, nominal_model, scale_masses
from blf_mujoco.arms.conventions import check_arm, check_finite, clear_limits_cache, inertia_report, joint_limits, model_limits
from blf_mujoco.arms.erd import RobotParams, build_erd, build_shipped, erd_arms, erd_limits, shipped_arms, shipped_limits
from blf_mujoco.arms.importer import ArmFileError, ArmLimits, FileArmParams, build_file_arm, file_arm_limits, file_stamp, load_arm
from blf_mujoco.arms.mjwarnings import MUJOCO_LOGGER, log_mujoco_warning, mujoco_warnings_captured
from blf_mujoco.arms.registry import MODELS, ModelEntry, NoParams, get_model, model_names, register_model
from blf_mujoco.arms.scene import add_scene, look_at
from blf_mujoco.arms.serial import SerialArmParams, build_serial_arm
from blf_mujoco.schema import StrictModel

__all__ = ["INTEGRATORS", "MODELS", "MODELS_DIR", "MUJOCO_LOGGER", "ArmFileError", "ArmLimits", "FileArmParams",
           "ModelEntry", "NoParams", "RobotParams", "SerialArmParams", "add_scene", "build_erd", "build_file_arm",
           "build_serial_arm", "build_shipped", "check_arm", "check_finite", "clear_caches", "compile_nominal",
           "compile_plant", "erd_arms", "erd_limits", "file_arm_limits", "get_model", "inertia_report",
           "joint_limits", "load_arm", "log_mujoco_warning", "look_at", "model_limits", "model_names",
           "mujoco_warnings_captured", "nominal_model", "register_model", "scale_masses", "shipped_arms",
           "shipped_limits"]

MODELS_DIR = shipped.MODELS_DIR


def clear_caches() -> None:
    """Forget every cached import, compiled nominal model and limits (the next use rebuilds them)."""
    from blf_mujoco.arms.importer import clear_load_cache

    clear_load_cache()
    clear_compile_cache()
    clear_limits_cache()


def _from_file(filename: str) -> Callable[[StrictModel], mujoco.MjSpec]:
    path = MODELS_DIR / filename

    def build(params: StrictModel) -> mujoco.MjSpec:
        return mujoco.MjSpec.from_file(str(path))

    return build


def _register() -> None:
    register_model("one_link", "the paper's one-link arm, eq. (44)")(_from_file("one_link.xml"))
    register_model("two_link", "planar two-link arm in a vertical plane")(_from_file("two_link.xml"))
    for name, arm in shipped_arms().items():
        register_model(name, arm.description, RobotParams, limits=lambda p, _n=name: shipped_limits(_n))(
            lambda p, _n=name: build_shipped(_n, armature=p.armature, contacts=p.contacts))
    register_model("serial_arm", "parametric serial arm, 1-7 joints", SerialArmParams)(build_serial_arm)
    for name, (path, chain) in erd_arms().items():
        register_model(f"erd_{name}", f"{path.stem} ({len(chain)} DOF) from example-robot-data, gripper removed",
                       RobotParams, limits=lambda p, _n=name: erd_limits(_n))(
            lambda p, _n=name: build_erd(_n, armature=p.armature, contacts=p.contacts))
    register_model("file", "an arm from an MJCF or URDF file ([model.params] file, joints, lock)",
                   FileArmParams, limits=file_arm_limits, stamp=lambda p: file_stamp(p.file))(build_file_arm)


_register()
