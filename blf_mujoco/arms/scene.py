"""The one scene builder: what every arm gets around it (a light, a ``side`` camera, a floor, the
offscreen buffer video renders into), whichever route built the arm (the serial arm, an imported
file, example-robot-data).

Each element is added only when the spec has none of its kind (a light; a camera named ``side``; a
plane geom), so an MJCF file's own scene is kept. :func:`auto_view` places camera and floor from a
compiled arm when its source gives none.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

#: The offscreen buffer (pixels) the video renders into, at least.
OFFSCREEN = (1280, 720)


def look_at(pos, target) -> list[float]:
    """MuJoCo camera ``xyaxes`` for a camera at ``pos`` looking at ``target`` with z up."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return [float(v) for v in np.concatenate([x, y])]


def auto_view(model: mujoco.MjModel) -> dict:
    """Camera and floor for a compiled arm at its reference pose: the camera 1.5 reaches off the
    bodies' mean position, looking at it; the floor 3 reaches wide (at least 2 m) under the lowest body."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pts = data.xpos[1:] if model.nbody > 1 else np.zeros((1, 3))
    centre = pts.mean(axis=0)
    reach = max(0.3, float(np.max(np.linalg.norm(pts - pts[0], axis=1))) if len(pts) else 0.3)  # m
    target = [float(centre[0]), float(centre[1]), float(max(centre[2], 0.0))]
    return {"camera_pos": [target[0] + 1.5 * reach, target[1] - 1.5 * reach, target[2] + 0.8 * reach],
            "camera_target": target, "floor_size": max(2.0, 3 * reach),
            "floor_z": min(0.0, float(pts[:, 2].min()))}


def add_scene(spec: mujoco.MjSpec, camera_pos: Sequence[float], camera_target: Sequence[float], *,
              floor_size: float = 2.0, floor_z: float = 0.0, light_pos: Sequence[float] = (0.5, -1.5, 2.5),
              contacts: bool = False, geom_rgba: Sequence[float] | None = None) -> None:
    """Add a light ``key`` at ``light_pos`` (m), a camera ``side`` at ``camera_pos`` looking at
    ``camera_target`` (m), and a floor plane ``floor`` (half size ``floor_size`` m, at height
    ``floor_z`` m; colliding only with ``contacts``), each where the spec has none; ``geom_rgba``
    recolours the arm's geoms first. The offscreen buffer is made at least :data:`OFFSCREEN`."""
    world = spec.worldbody
    if geom_rgba is not None:
        for geom in spec.geoms:
            geom.rgba = list(geom_rgba)
    if not list(spec.lights):
        light = world.add_light()
        light.name = "key"
        light.pos = list(light_pos)
        light.dir = [-0.2, 0.5, -1.0]
    if "side" not in [c.name for c in spec.cameras]:
        cam = world.add_camera()
        cam.name = "side"
        cam.pos = list(camera_pos)
        cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        cam.alt.xyaxes = look_at(camera_pos, camera_target)
    if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.geoms):
        floor = world.add_geom()
        floor.name = "floor"
        floor.type = mujoco.mjtGeom.mjGEOM_PLANE
        floor.size = [floor_size, floor_size, 0.05]
        floor.pos = [0.0, 0.0, floor_z]
        floor.rgba = [0.85, 0.85, 0.85, 1.0]
        floor.contype = 1 if contacts else 0
        floor.conaffinity = 1 if contacts else 0
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, OFFSCREEN[0])
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, OFFSCREEN[1])


def add_motors(spec: mujoco.MjSpec, joints: Sequence[str], names: Sequence[str]) -> None:
    """One torque ``<motor>`` per joint, in order: gear 1, ctrllimited with ctrlrange [-1, 1] until
    :func:`blf_mujoco.arms.compile.compile_plant` sets it to [-tau_d, tau_d]; no force limit."""
    for joint, name in zip(joints, names):
        act = spec.add_actuator()
        act.name = name
        act.set_to_motor()
        act.target = joint
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [1, 0, 0, 0, 0, 0]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-1.0, 1.0]
