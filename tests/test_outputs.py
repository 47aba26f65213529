"""Outputs are whole or absent: a run folder is staged and renamed into place; reruns leave no
leftovers; concurrent runs into one folder each commit whole; a failed run leaves the old folder."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from blf_mujoco import cli, runner, scenario
from blf_mujoco.recording import Observer

SHORT = ["--set", "sim.t_end=0.3", "--set", "metrics.settle_time=0.1"]


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_rerun_into_a_used_folder_holds_that_run_only(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", "paper_one_link", *SHORT, "--out", str(out), "--quiet"]) == 0
    assert "fig1a_errors.png" in _files(out)
    assert cli.main(["run", "paper_one_link", *SHORT, "--set", "output.plots=false", "--out", str(out), "--quiet"]) == 0
    assert _files(out) == ["metrics.json", "scenario.toml", "timeseries.npz"]  # no figures of the first run
    assert _files(tmp_path) == ["run"]  # no staging or old folder left beside it


def test_two_runs_into_one_folder_at_once_each_commit_whole(tmp_path):
    out = tmp_path / "run"
    for _trial in range(3):
        procs = [subprocess.Popen([sys.executable, "-m", "blf_mujoco", "run", "paper_one_link", "--set",
                                   f"sim.t_end={t_end}", "--set", "metrics.settle_time=0.1", "--set",
                                   "output.plots=false", "--out", str(out), "--quiet"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                 for t_end in (1.0, 1.5)]
        codes = [p.wait(timeout=120) for p in procs]
        assert codes == [0, 0], [p.stderr.read() for p in procs]
        steps = json.loads((out / "metrics.json").read_text())["steps"]
        with np.load(out / "timeseries.npz") as z:  # a whole archive (CRC checked on read)
            columns = {k: z[k] for k in z.files}
        assert steps in (1000, 1500) and len(columns["t"]) == steps  # one run's files, not a mixture
        assert _files(out) == ["metrics.json", "scenario.toml", "timeseries.npz"]
        assert _files(tmp_path) == ["run"]


class _Boom(Observer):
    every = 50

    def __call__(self, k, t, setup):
        if k >= 100:
            raise RuntimeError("the observer failed")


def test_a_run_that_fails_leaves_the_previous_folder_as_it_was(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", "paper_one_link", *SHORT, "--out", str(out), "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    setup = runner.build(scenario.resolve(scenario.load("paper_one_link", ["sim.t_end=1", "metrics.settle_time=0.1"])))
    with pytest.raises(RuntimeError, match="observer failed"):
        runner.execute(setup, out, make_observers=lambda folder: (_Boom(),))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _files(tmp_path) == ["run"]


@pytest.mark.parametrize("flag,value", [("--out", "file"), ("--video", "folder"), ("--video", "/proc/x.mp4")])
def test_unwritable_outputs_are_refused_before_the_run(tmp_path, capsys, flag, value):
    (tmp_path / "file").write_text("not a folder")
    (tmp_path / "folder.mp4").mkdir()
    target = {"file": str(tmp_path / "file"), "folder": str(tmp_path / "folder.mp4")}.get(value, value)
    args = ["run", "paper_one_link", *SHORT, "--quiet", flag, target]
    if flag == "--video":
        args += ["--out", str(tmp_path / "run")]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()


def test_compare_writes_its_folder_whole(tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "paper_one_link", *SHORT, "--controllers", "pd,blf_none", "--out", str(out), "--quiet"]
    assert cli.main(args) == 0
    (out / "stale.txt").write_text("from an earlier compare")
    assert cli.main(args) == 0
    assert "stale.txt" not in _files(out) and {"compare.md", "compare.csv", "pd", "blf_none"} <= set(_files(out))
    assert _files(tmp_path) == ["cmp"]


def test_a_video_is_whole_or_absent(tmp_path):
    from blf_mujoco import video

    try:
        video.select_backend()
    except Exception as exc:  # noqa: BLE001 - no headless OpenGL here
        pytest.skip(f"no offscreen rendering: {exc}")
    clip = tmp_path / "clip.mp4"
    assert cli.main(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(tmp_path / "run"),
                     "--video", str(clip), "--size", "320x240", "--fps", "10"]) == 0
    assert clip.stat().st_size > 0 and _files(tmp_path) == ["clip.mp4", "run"]
    # A run that raises midway leaves no video (and no temporary file) behind.
    res = scenario.resolve(scenario.load("paper_one_link", ["sim.t_end=1", "metrics.settle_time=0.1", "video.enabled=true",
                                                            f"video.file={json.dumps(str(tmp_path / 'broken.mp4'))}",
                                                            "video.width=320", "video.height=240", "video.fps=10"]))
    setup = runner.build(res)
    with pytest.raises(RuntimeError, match="observer failed"):
        runner.simulate(setup, observers=(video.recorder_for(setup, None), _Boom()))
    assert _files(tmp_path) == ["clip.mp4", "run"]
