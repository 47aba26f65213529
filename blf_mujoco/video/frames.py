"""Frames of the arm at q with the ghost at y_d, the end-effector trails and the side panel."""


from __future__ import annotations

import copy
from collections import deque

import mujoco
import numpy as np

from blf_mujoco.video.camera import _forward_kinematics, _tip_position, pick_camera, tip_of
from blf_mujoco.video.gl import _gl_renderer_name, _is_software, make_renderer
from blf_mujoco.video.panel import GHOST_RGBA, REF_TRAIL_RGBA, TIP_TRAIL_RGBA, Panel


# ------------------------------------------------------------------------------- frames
class FrameRenderer:
    """Renders frames of the arm at q with the ghost at y_d, trails and the side panel.

    Uses its own copy of the model (so the plant's model is never touched) with the offscreen
    buffer enlarged to the frame and a smaller shadow map (at most 1024 px: software GL renders
    MuJoCo's default 4096 px map about 2x slower), and its own MjData for the arm and the ghost.
    On a software rasteriser (Mesa's llvmpipe) multisampling is turned off, which halves the cost
    of a frame; on a GPU the model's setting (4x by default) is kept.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, camera: str = "auto",
                 ghost: bool = True, trail_frames: int = 0, panel: Panel | None = None, log=None):
        self.model = copy.copy(model)
        vis = self.model.vis
        self.panel = panel
        self.width, self.height = width, height
        self.scene_width = width - (panel.width if panel is not None else 0)
        vis.global_.offwidth = max(int(vis.global_.offwidth), self.scene_width)
        vis.global_.offheight = max(int(vis.global_.offheight), height)
        vis.quality.shadowsize = min(int(vis.quality.shadowsize), 1024)
        self.camera = pick_camera(self.model, camera, self.scene_width / height, log)
        self.data = mujoco.MjData(self.model)
        self.ghost = mujoco.MjData(self.model)  # the arm at q = y_d (drawn if ``show_ghost``)
        self.show_ghost = ghost
        self.tip = tip_of(self.model)
        self.ref_trail: deque = deque(maxlen=max(trail_frames, 0) or 1)
        self.tip_trail: deque = deque(maxlen=max(trail_frames, 0) or 1)
        self.trail = trail_frames > 0
        self.option = mujoco.MjvOption()
        self.pert = mujoco.MjvPerturb()
        self.renderer = make_renderer(self.model, self.scene_width, height, log)
        self.gl_renderer = _gl_renderer_name()
        if _is_software(self.gl_renderer) and vis.quality.offsamples > 0:
            # Multisampling doubles the cost of a frame on a software rasteriser (resolve and read).
            self.renderer.close()
            vis.quality.offsamples = 0
            self.renderer = make_renderer(self.model, self.scene_width, height, log)
        self.frame = np.zeros((height, width, 3), dtype=np.uint8)
        self._scene_px = np.zeros((height, self.scene_width, 3), dtype=np.uint8)
        extent = float(self.model.stat.extent)
        self._ball = np.array([0.012 * extent, 0, 0])
        self._eye = np.eye(3).ravel()

    def _add_ghost(self, scn: mujoco.MjvScene) -> None:
        g = self.ghost
        n0 = scn.ngeom
        mujoco.mjv_addGeoms(self.model, g, self.option, self.pert, mujoco.mjtCatBit.mjCAT_DYNAMIC, scn)
        for i in range(n0, scn.ngeom):
            geom = scn.geoms[i]
            geom.rgba[:] = GHOST_RGBA
            geom.matid = -1
            geom.segid = -1

    def _add_geom(self, scn: mujoco.MjvScene) -> mujoco.MjvGeom | None:
        if scn.ngeom >= scn.maxgeom:
            return None
        geom = scn.geoms[scn.ngeom]
        scn.ngeom += 1
        return geom

    def _add_trail(self, scn: mujoco.MjvScene, points, rgba) -> None:
        for a, b in zip(list(points)[:-1], list(points)[1:]):
            geom = self._add_geom(scn)
            if geom is None:
                return
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                                self._eye, np.asarray(rgba, dtype=np.float32))
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 3.0, a, b)

    def render(self, t: float, q: np.ndarray, yd: np.ndarray, tau: np.ndarray,
               e1: np.ndarray | None = None) -> np.ndarray:
        """The frame at time t (s) for the arm at q, reference y_d, torque tau; (H, W, 3) uint8."""
        self.data.qpos[:] = q
        _forward_kinematics(self.model, self.data)
        r = self.renderer
        r.update_scene(self.data, camera=self.camera, scene_option=self.option)
        scn = r.scene
        self.ghost.qpos[:] = yd
        _forward_kinematics(self.model, self.ghost)
        if self.show_ghost:
            self._add_ghost(scn)
        ref_tip = _tip_position(self.ghost, self.tip)
        if self.trail:
            self.tip_trail.append(_tip_position(self.data, self.tip))
            self.ref_trail.append(ref_tip)
            self._add_trail(scn, self.ref_trail, REF_TRAIL_RGBA)
            self._add_trail(scn, self.tip_trail, TIP_TRAIL_RGBA)
        geom = self._add_geom(scn)
        if geom is not None:
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE, self._ball, ref_tip, self._eye,
                                np.asarray(REF_TRAIL_RGBA, dtype=np.float32))
        r.render(out=self._scene_px)
        self.frame[:, : self.scene_width] = self._scene_px
        if self.panel is not None:
            e1 = np.asarray(q) - np.asarray(yd) if e1 is None else e1
            self.frame[:, self.scene_width:] = self.panel.draw(t, e1, tau)
        return self.frame

    def close(self) -> None:
        self.renderer.close()
