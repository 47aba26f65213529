"""Offscreen video of a run: OpenGL backend selection, the decorated scene, the side panel, MP4.

A :class:`VideoRecorder` is a loop :class:`~blf_mujoco.recording.Observer`: every ``every``
control periods it renders the arm with :class:`mujoco.Renderer`, headless, adds what the run is
about, and encodes the frame into an H.264 MP4. With the video off nothing here is imported or
called, so the control loop does no extra work.

What a frame shows (docs/video.md):

- the arm at its simulated q, seen from the model's camera ``side`` if it has one, else from a
  free camera framed on the sphere the arm can reach (or the camera ``[video] camera`` names);
- a translucent green ghost of the arm at q = y_d(t), the reference it tracks;
- the end-effector trails of the last ``[video] trail`` seconds: green for the reference
  (the ghost's tip), yellow for the arm's tip, and a green ball at the reference tip;
- a side panel: t, and per joint |e1| against its barrier k1 and |tau| against tau_d, as bars
  (green below 80 %, orange below 100 %, red at the bound) with the peak so far as a tick.

OpenGL backend. MuJoCo's Python bindings fix their GL backend from ``MUJOCO_GL`` when ``mujoco``
is first imported, which in this package happens long before a scenario says that it wants a
video. So :func:`select_backend` picks the backend itself and :func:`make_renderer` hands its
context class to ``mujoco.Renderer`` for the one construction (the module attribute the Renderer
reads, restored right after). The choice: ``MUJOCO_GL`` if it is set (``egl``, ``osmesa`` or
``glfw``; nothing else is tried), else EGL (headless; Mesa's llvmpipe on a CPU, the driver on a
GPU), else OSMesa, with a one-line note on stderr saying why EGL was skipped. Whether EGL works
is probed once per process in a child process: a failed EGL import in this process would leave
PyOpenGL bound to EGL and rule out the fallback. When nothing works, :class:`VideoUnavailable`
says why in one line, before the run starts.

Encoder: PyAV (package ``av``), whose wheels bring their own FFmpeg with libx264; no system
ffmpeg is used. The frame rate is the requested fps rounded to a whole number of control
periods per frame, and is written exactly (a rational rate, e.g. 1000/33 fps for 30 fps at
1 kHz), so the video plays in real time.

The package: :mod:`~blf_mujoco.video.gl` (the backend), :mod:`~blf_mujoco.video.camera`,
:mod:`~blf_mujoco.video.panel`, :mod:`~blf_mujoco.video.frames` (the renderer),
:mod:`~blf_mujoco.video.mp4` (the encoder) and :mod:`~blf_mujoco.video.recorder` (the observer).
"""

from blf_mujoco.video import gl
from blf_mujoco.video.camera import camera_sees_arm, free_camera, pick_camera, tip_of
from blf_mujoco.video.frames import FrameRenderer
from blf_mujoco.video.gl import BACKENDS, USABLE_MUJOCO_GL, VideoUnavailable, make_renderer, select_backend
from blf_mujoco.video.mp4 import Mp4Writer
from blf_mujoco.video.panel import _GREEN, _ORANGE, _RED, GHOST_RGBA, REF_TRAIL_RGBA, TIP_TRAIL_RGBA, Panel
from blf_mujoco.video.recorder import VideoRecorder, frame_period, panel_width, recorder_for

__all__ = [
    "BACKENDS", "GHOST_RGBA", "REF_TRAIL_RGBA", "TIP_TRAIL_RGBA", "USABLE_MUJOCO_GL", "_GREEN", "_ORANGE", "_RED",
    "FrameRenderer", "Mp4Writer", "Panel", "VideoRecorder", "VideoUnavailable", "camera_sees_arm", "frame_period",
    "free_camera", "gl", "make_renderer", "panel_width", "pick_camera", "recorder_for", "select_backend", "tip_of",
]
