"""Offscreen video: headless rendering on the CPU, the decorated frame, the MP4, the errors."""

from fractions import Fraction

import mujoco
import numpy as np
import pytest

from blf_mujoco import arms, cli, runner, scenario, video
from blf_mujoco.errors import ConfigValueError, ScenarioError

BLUE = np.array([0.2, 0.45, 0.8]) * 255  # link1_visual of one_link.xml / two_link.xml


@pytest.fixture(scope="module")
def backend():
    """The OpenGL backend; the rendering tests skip only if none at all works here."""
    try:
        return video.select_backend()[0]
    except video.VideoUnavailable as exc:
        pytest.skip(f"no OpenGL backend can render offscreen on this machine: {exc}")


def _near(img: np.ndarray, rgb: np.ndarray, tol: float = 40.0) -> int:
    """Number of pixels within ``tol`` of ``rgb`` (per channel)."""
    return int(np.all(np.abs(img.astype(float) - rgb) < tol, axis=-1).sum())


def _greenish(img: np.ndarray) -> int:
    """Pixels clearly green (the translucent ghost, blended with what is behind it)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(((g > r + 40) & (g > b + 40)).sum())


def _compiled(name: str) -> mujoco.MjModel:
    return arms.compile_nominal(arms.get_model(name).builder())


def _renderer(model, **kw) -> video.FrameRenderer:
    n = model.nu
    names = [model.joint(i).name for i in range(n)]
    panel = video.Panel(video.panel_width(480), 270, "test", names, np.full(n, 0.5), "k1", np.full(n, 10.0))
    return video.FrameRenderer(model, 480, 270, kw.pop("camera", "auto"), kw.pop("ghost", True),
                               kw.pop("trail_frames", 5), panel)


def test_frames_render_headless_and_show_arm_ghost_and_panel(backend):
    fr = _renderer(_compiled("one_link"))
    try:
        frame = fr.render(0.5, np.array([-0.4]), np.array([0.4]), np.array([3.0])).copy()
        scene, panel = frame[:, : fr.scene_width], frame[:, fr.scene_width:]
        assert scene.std() > 10 and panel.std() > 10  # not blank
        assert _near(scene, BLUE) > 50  # the arm
        assert _greenish(scene) > 100  # the ghost at y_d = 0.4 rad, away from q = -0.4 rad
        fr.show_ghost = False
        no_ghost = fr.render(0.5, np.array([-0.4]), np.array([0.4]), np.array([3.0]))[:, : fr.scene_width]
        assert _greenish(no_ghost) < _greenish(scene) / 3  # left: the reference tip's ball
        # The panel's bars follow |e1| / k1 and |tau| / tau_d: a larger error fills more bar.
        small = fr.panel.draw(0.0, np.array([0.05]), np.array([1.0])).copy()
        fr.panel.peak_e1[:] = 0.0
        large = fr.panel.draw(0.0, np.array([0.45]), np.array([1.0]))
        bar = lambda img: _near(img, np.array(video._GREEN), 30) + _near(img, np.array(video._ORANGE), 30)  # noqa: E731
        assert bar(large) > bar(small)
    finally:
        fr.close()


def test_a_model_without_a_side_camera_gets_a_framed_free_camera(backend):
    spec = arms.get_model("two_link").builder()
    spec.delete(spec.camera("side"))
    model = spec.compile()
    assert isinstance(video.pick_camera(model, "auto"), mujoco.MjvCamera)
    with pytest.raises(ConfigValueError, match="no camera 'top'"):
        video.pick_camera(model, "top")
    fr = _renderer(model, ghost=False)
    try:
        for q in ([0.0, 0.0], [1.2, -1.0], [-1.2, 1.5]):  # the arm stays in view wherever it goes
            scene = fr.render(0.0, np.array(q), np.array(q), np.zeros(2))[:, : fr.scene_width]
            assert _near(scene, BLUE) > 30, q
    finally:
        fr.close()


def test_a_side_camera_that_does_not_see_the_arm_is_replaced(backend):
    model = _compiled("two_link")
    assert video.camera_sees_arm(model, 0) == 1.0 and video.pick_camera(model) == 0
    model.cam_quat[0] = [0.0, 0.0, 0.7071068, 0.7071068]  # the same camera, turned away from the arm
    notes = []
    assert video.camera_sees_arm(model, 0) == 0.0
    assert isinstance(video.pick_camera(model, "auto", log=notes.append), mujoco.MjvCamera)
    assert "sees 0% of the arm" in notes[0]
    assert video.pick_camera(model, "side") == 0  # named explicitly: used as it is


def test_frame_rate_is_a_whole_number_of_control_periods_and_exact():
    assert video.frame_period(30.0, 0.001) == (33, Fraction(1000, 33))
    assert video.frame_period(25.0, 0.002) == (20, Fraction(25))
    assert video.frame_period(5000.0, 0.001) == (1, Fraction(1000))


def test_cli_video_writes_an_mp4_that_decodes_and_leaves_the_run_unchanged(backend, root, tmp_path):
    import av

    path = tmp_path / "clip.mp4"
    args = ["--set", "sim.t_end=0.5", "--set", "metrics.settle_time=0.1"]
    scn = str(root / "scenarios" / "paper_one_link.toml")
    rc = cli.main(["run", scn, "--out", str(tmp_path / "run"), "--quiet", "--video", str(path),
                   "--fps", "10", "--size", "320x240"] + args)
    assert rc == 0 and path.stat().st_size > 0
    with av.open(str(path)) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert (stream.codec_context.width, stream.codec_context.height) == (320, 240)
        assert stream.average_rate == 10
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == 5  # after control periods 0, 100, ..., 400 of 500
    assert all(f.std() > 10 for f in frames)
    # The recording observes only: the run's outputs equal those of a run without video.
    with_video = np.load(tmp_path / "run" / "timeseries.npz")
    _, plain = runner.run_scenario(scenario.load(scn, args[1::2]), None)
    for key, value in plain.series.items():
        np.testing.assert_array_equal(with_video[key], value)


@pytest.mark.parametrize("flags, key", [
    (["--video", "clip.avi"], "video.file"),
    (["--video", "clip.mp4", "--set", "video.camera=top"], "video.camera"),
    (["--video", "clip.mp4", "--set", "video.fps=0"], "video.fps"),
    (["--video", "clip.mp4", "--size", "321x240"], "video.width"),
])
def test_bad_video_options_are_one_line_and_write_nothing(root, tmp_path, capsys, flags, key):
    out = tmp_path / "run"
    flags = [f if not f.startswith("clip.") else str(tmp_path / f) for f in flags]
    rc = cli.main(["run", str(root / "scenarios" / "paper_one_link.toml"), "--out", str(out), "--quiet"] + flags)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and f": {key}: " in err, err
    assert not out.exists() and not any(tmp_path.glob("clip.*"))


def test_no_backend_is_a_one_line_error_before_the_run(root, tmp_path, monkeypatch):
    monkeypatch.setattr(video.gl, "_selected", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(video.gl, "_probe", lambda name: "libEGL.so.1: cannot open shared object file")

    def no_osmesa(name):
        raise ImportError("libOSMesa.so.8: cannot open shared object file")

    monkeypatch.setattr(video.gl, "_context_class", no_osmesa)
    res = scenario.resolve(scenario.load(root / "scenarios" / "paper_one_link.toml", ["video.enabled=true"]))
    setup = runner.build(res)
    with pytest.raises(ScenarioError) as err:
        video.recorder_for(setup, tmp_path / "run")
    msg = str(err.value)
    assert err.value.key == "video" and "\n" not in msg
    assert "egl: libEGL.so.1" in msg and "osmesa: libOSMesa.so.8" in msg and "apt-get install" in msg
    assert not (tmp_path / "run").exists()


def test_egl_missing_falls_back_to_osmesa_with_a_message(monkeypatch):
    monkeypatch.setattr(video.gl, "_selected", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(video.gl, "_probe", lambda name: "libEGL.so.1: cannot open shared object file")
    tried = []

    class FakeContext:
        pass

    monkeypatch.setattr(video.gl, "_context_class", lambda name: tried.append(name) or FakeContext)
    notes = []
    assert video.select_backend(notes.append) == ("osmesa", FakeContext)
    assert tried == ["osmesa"]  # EGL was never imported in this process
    assert len(notes) == 1 and "EGL is not usable (libEGL.so.1" in notes[0] and "osmesa" in notes[0]


def test_mujoco_gl_that_cannot_render_offscreen_is_refused(monkeypatch):
    monkeypatch.setattr(video.gl, "_selected", None)
    monkeypatch.setenv("MUJOCO_GL", "wgl")
    with pytest.raises(video.VideoUnavailable, match="MUJOCO_GL='wgl' cannot render offscreen"):
        video.select_backend()


def test_the_video_samples_the_runs_reference_not_a_second_one(root, monkeypatch, tmp_path):
    """The recorder takes ``setup.reference`` (no second build: a second IK solve for a cartesian
    reference); no GL backend is needed to check it."""
    from blf_mujoco import references
    from blf_mujoco.video import recorder

    setup = runner.build(scenario.resolve(scenario.load("paper_one_link", ["video.enabled=true"])))

    class Fake:
        def __init__(self, *a, **k):
            self.frames, self.gl_renderer = 0, ""

        def close(self):
            pass

    monkeypatch.setattr(recorder, "FrameRenderer", Fake)
    monkeypatch.setattr(recorder, "Mp4Writer", Fake)
    monkeypatch.setattr(references, "build_reference", lambda *a, **k: pytest.fail("a second reference"))
    rec = video.recorder_for(setup, tmp_path)
    assert rec.reference is setup.reference
    rec.close()
