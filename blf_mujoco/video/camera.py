"""The scene's geometry: forward kinematics, the end-effector tip, the free camera framed on the
reachable sphere and the choice of camera (``[video] camera``)."""


from __future__ import annotations

import math

import mujoco
import numpy as np

from blf_mujoco.errors import ConfigValueError


# ------------------------------------------------------------------------------- scene
def _forward_kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Positions of bodies, geoms, sites, cameras and lights for data.qpos (no dynamics)."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)


def tip_of(model: mujoco.MjModel) -> tuple[str, int]:
    """The end effector: the site named ``tip`` if there is one, else the deepest body."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tip")
    if sid >= 0:
        return "site", sid
    depth = np.zeros(model.nbody, dtype=int)
    for b in range(1, model.nbody):
        depth[b] = depth[model.body_parentid[b]] + 1
    return "body", int(np.flatnonzero(depth == depth.max())[-1])


def _tip_position(data: mujoco.MjData, tip: tuple[str, int]) -> np.ndarray:
    kind, i = tip
    return (data.site_xpos[i] if kind == "site" else data.xpos[i]).copy()


def free_camera(model: mujoco.MjModel) -> mujoco.MjvCamera:
    """A free camera framed on the sphere the arm can reach, looking across its plane of motion.

    The sphere is centred on the first body and reaches the farthest body or geom of the arm at
    qpos0 (geom bounding radii included); the scene's static geoms (floor, ...) are left out. If
    every joint turns about one world axis (a planar arm), the camera looks along that axis;
    otherwise it looks obliquely from the front and above.
    """
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    data = mujoco.MjData(model)
    _forward_kinematics(model, data)
    if model.nbody < 2:
        return cam
    base = data.xpos[1].copy()
    points = _arm_points(model, data)
    reach = float(np.max(np.linalg.norm(points - base, axis=1)))
    arm_geoms = np.flatnonzero(model.geom_bodyid > 0)
    if len(arm_geoms):
        d = np.linalg.norm(data.geom_xpos[arm_geoms] - base, axis=1) + model.geom_rbound[arm_geoms]
        reach = max(reach, float(np.max(d)))
    reach = reach if reach > 0 else float(model.stat.extent)
    fovy = math.radians(float(model.vis.global_.fovy))
    # Halfway between the base and the middle of the arm at qpos0: an arm that stands up (most
    # industrial arms) stays mostly above its base, one that is stretched out sweeps around it.
    middle = 0.5 * (points.min(axis=0) + points.max(axis=0))
    cam.lookat[:] = 0.5 * (base + middle)
    cam.distance = 0.9 * reach / math.sin(fovy / 2)
    axes = data.xaxis[: model.njnt]
    planar = len(axes) > 0 and np.all(np.abs(axes @ axes[0]) > 0.999)
    if planar and abs(axes[0][2]) < 0.9:
        a = axes[0] / np.linalg.norm(axes[0])
        if np.cross(a, [0.0, 0.0, 1.0])[0] < 0:  # keep +x to the right of the image
            a = -a
        cam.azimuth = math.degrees(math.atan2(a[1], a[0]))
        cam.elevation = -10.0
    elif planar:  # the arm moves in a horizontal plane: look down on it
        cam.azimuth, cam.elevation = 90.0, -65.0
    else:
        cam.azimuth, cam.elevation = 135.0, -25.0
    return cam


def _arm_points(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """World positions of the arm's bodies and geoms (the world body's own geoms left out)."""
    geoms = np.flatnonzero(model.geom_bodyid > 0)
    return np.vstack([data.xpos[1:], data.geom_xpos[geoms]])


def camera_sees_arm(model: mujoco.MjModel, cam_id: int, aspect: float = 16 / 9) -> float:
    """Fraction of the arm's body and geom centres (at qpos0) inside the view of camera ``cam_id``."""
    data = mujoco.MjData(model)
    _forward_kinematics(model, data)
    pts = _arm_points(model, data)
    if not len(pts):
        return 0.0
    R = data.cam_xmat[cam_id].reshape(3, 3)  # columns: right, up, backwards
    v = (pts - data.cam_xpos[cam_id]) @ R
    depth = -v[:, 2]
    ty = math.tan(math.radians(float(model.cam_fovy[cam_id])) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (depth > 0) & (np.abs(v[:, 1] / depth) < ty) & (np.abs(v[:, 0] / depth) < ty * aspect)
    return float(inside.mean())


def pick_camera(model: mujoco.MjModel, name: str = "auto", aspect: float = 16 / 9,
                log=None) -> int | mujoco.MjvCamera:
    """``"auto"``: the model's camera ``side`` if present and it sees the arm, else
    :func:`free_camera`; ``"free"``: :func:`free_camera`; any other name: that camera of the model
    (ConfigValueError if none)."""
    if name == "auto":
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "side")
        if cid < 0:
            return free_camera(model)
        seen = camera_sees_arm(model, cid, aspect)
        if seen >= 0.5:
            return cid
        if log is not None:
            log(f"video: the model's camera 'side' sees {seen:.0%} of the arm; using a free camera")
        return free_camera(model)
    if name == "free":
        return free_camera(model)
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ConfigValueError("video.camera", f"the model has no camera {name!r} (cameras: "
                               f"{', '.join(n for n in names if n) or 'none'}; or \"auto\", \"free\")")
    return cid
