"""The parametric serial arm (``model.name = "serial_arm"``): 1-7 uniform cylinders along +z."""

from __future__ import annotations

import mujoco
from pydantic import Field

from blf_mujoco.arms.scene import add_motors, add_scene
from blf_mujoco.schema import NonNegativeFloat, PositiveFloat, StrictModel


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
    reach = sum(p.link_length * p.length_ratio**i for i in range(p.n))  # m
    add_scene(spec, [0.6 * reach, -2.0 * reach - 0.4, 0.9 * reach], [0.0, 0.0, 0.5 * reach],
              floor_size=2.0 * reach, light_pos=(0.5, -1.5, 3.0))
    parent = spec.worldbody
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
    add_motors(spec, [f"joint{i + 1}" for i in range(p.n)], [f"motor{i + 1}" for i in range(p.n)])
    key = spec.add_key()
    key.name = "home"
    key.qpos = [0.0] * p.n
    return spec
