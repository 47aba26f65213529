"""The loop observer that records a run (:class:`VideoRecorder`) and :func:`recorder_for`, which
builds it from ``[video]`` before the run starts."""


from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from blf_mujoco.build import Setup
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.recording import Observer
from blf_mujoco.references import RefSample
from blf_mujoco.video import gl
from blf_mujoco.video.frames import FrameRenderer
from blf_mujoco.video.gl import VideoUnavailable
from blf_mujoco.video.mp4 import Mp4Writer
from blf_mujoco.video.panel import Panel


# ------------------------------------------------------------------------------- observer
def frame_period(fps: float, control_dt: float) -> tuple[int, Fraction]:
    """(control periods per frame, exact frame rate) for a requested fps at control period dt."""
    every = max(1, int(round(1.0 / (fps * control_dt))))
    dt = Fraction(control_dt).limit_denominator(10**9)
    return every, 1 / (every * dt)


def panel_width(width: int) -> int:
    return int(np.clip(round(0.3 * width / 2) * 2, 160, 480))


class VideoRecorder(Observer):
    """Records the run as an MP4 while it runs; built (and checked) before the run starts.

    Frame j shows the plant after control period j * every, at t = (j * every + 1) dt. The
    recorder reads only the measurable state q and the torque the plant applied (``plant.ctrl``,
    after clamping to ctrlrange), and samples the run's own reference (``setup.reference``, built
    once by :func:`blf_mujoco.build.build`; sampling it has no state) at t.
    """

    def __init__(self, setup: Setup, path: Path, cfg, log=None):
        res = setup.resolved
        self.path = Path(path)
        self.every, self.rate = frame_period(cfg.fps, res.control_dt)
        barriers = getattr(setup.controller, "barriers", {})
        if "e1" in barriers:
            e1_bound, e1_name = np.asarray(barriers["e1"], dtype=float), "k1"
        else:
            e1_bound, e1_name = res.b1, "b1"
        pw = panel_width(cfg.width) if cfg.panel else 0
        panel = (Panel(pw, cfg.height, res.cfg.scenario.name, res.joint_names, e1_bound, e1_name, res.tau_d)
                 if cfg.panel else None)
        trail_frames = int(round(cfg.trail * float(self.rate))) + 1 if cfg.trail > 0 else 0
        self.frames = FrameRenderer(setup.plant.model, cfg.width, cfg.height, cfg.camera, cfg.ghost,
                                    trail_frames, panel, log)
        try:
            self.writer = Mp4Writer(self.path, cfg.width, cfg.height, self.rate)
        except BaseException:
            self.frames.close()
            raise
        self.reference = setup.reference  # the run's reference: no second one (a second IK solve for cartesian)
        self._ref = RefSample(res.n)
        self._e1 = np.zeros(res.n)
        self._closed = False

    def __call__(self, k: int, t: float, setup: Setup) -> None:
        plant = setup.plant
        self.reference.sample(t, self._ref)
        np.subtract(plant.q, self._ref.yd, out=self._e1)
        self.writer.write(self.frames.render(t, plant.q, self._ref.yd, plant.ctrl, self._e1))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.writer.close()
        finally:
            self.frames.close()

    def abort(self) -> None:
        """The run failed: no video is left behind."""
        if self._closed:
            return
        self._closed = True
        try:
            self.writer.abort()
        finally:
            self.frames.close()

    def moved(self, staging: Path, final: Path) -> None:
        """The run folder was committed: a video written into its staging folder is now in ``final``."""
        try:
            self.path = final / self.path.relative_to(staging)
        except ValueError:
            pass

    def describe(self) -> str:
        if self.writer.frames == 0:
            return f"none written to {self.path}: the run stopped before its first frame"
        backend = gl._selected[0] if gl._selected else "?"
        renderer = self.frames.gl_renderer.split(" (")[0] or "unknown renderer"
        return f"{self.path} ({self.writer.frames} frames, {float(self.rate):.4g} fps; {backend}, {renderer})"


def recorder_for(setup: Setup, out_dir: Path | None, log=None) -> VideoRecorder | None:
    """The run's recorder if ``[video] enabled``, else None. Every reason it cannot be made
    (camera, backend, encoder) is a one-line :class:`~blf_mujoco.errors.ScenarioError`."""
    res = setup.resolved
    cfg = res.cfg.video
    if not cfg.enabled:
        return None
    path = Path(cfg.file)
    if not path.is_absolute():
        path = (out_dir if out_dir is not None else Path("runs") / res.cfg.scenario.name) / path
    scn = res.scenario
    try:
        return VideoRecorder(setup, path, cfg, log)
    except ConfigValueError as exc:
        raise scn.error(exc.key, exc.message) from None
    except VideoUnavailable as exc:
        raise scn.error("video", f"cannot record: {exc}") from None
