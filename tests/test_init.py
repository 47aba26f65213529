"""``blf-mujoco init MODEL``: a starter scenario that runs without violating anything, on every arm."""

import pytest

from blf_mujoco import arms, cli, runner, scenario

#: Every registered arm that needs no parameters (``file`` needs a file).
ARMS = [m for m in arms.model_names() if arms.get_model(m).build.__module__.startswith("blf_mujoco") and m != "file"]
#: Starter scenarios that do not hold yet (the closing note of the issue says why).
KNOWN = {
}


@pytest.mark.parametrize("name", [pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=KNOWN[m]))
                                  if m in KNOWN else m for m in ARMS])
def test_the_starter_scenario_of_every_arm_runs_with_no_violation(name, tmp_path, capsys):
    assert cli.main(["init", name]) == 0
    text = capsys.readouterr().out
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    res, r = runner.run_scenario(scenario.load(path), None)
    m = r.metrics
    assert r.status == "ok" and m["steps"] == m["steps_planned"], m["stop_reason"]
    assert all(sum(v) == 0 for v in m["violations"].values()), m["violations"]
    assert "omega dt" in text and res.cfg.model.name == name


def test_an_unknown_model_is_one_line(capsys):
    assert cli.main(["init", "no_such_arm"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown model" in err and "Traceback" not in err


def test_a_users_menagerie_style_arm_with_a_gripper_runs_from_init(tmp_path, capsys):
    """A user's MJCF (default classes, meshes in assets/, keyframes, position actuators, a gripper with
    an equality constraint; the fixture of tests/test_arm_import.py) from ``init FILE --joints``."""
    from test_arm_import import MJCF, _write_stl

    (tmp_path / "assets").mkdir()
    _write_stl(tmp_path / "assets" / "link.stl")
    arm = tmp_path / "toy.xml"
    arm.write_text(MJCF)
    assert cli.main(["init", str(arm), "--joints", "j1,j2,j3"]) == 0
    path = tmp_path / "toy_starter.toml"
    path.write_text(capsys.readouterr().out)
    r = runner.run_scenario(scenario.load(path), None)[1]
    assert r.status == "ok" and all(sum(v) == 0 for v in r.metrics["violations"].values()), r.metrics["stop_reason"]


def test_init_of_the_examples_arm_file_runs(tmp_path, capsys, root):
    assert cli.main(["init", str(root / "examples" / "my_arm.xml")]) == 0
    path = tmp_path / "my_arm_starter.toml"
    path.write_text(capsys.readouterr().out)
    r = runner.run_scenario(scenario.load(path), None)[1]
    assert r.status == "ok" and all(sum(v) == 0 for v in r.metrics["violations"].values())


def _chain(path, n):
    """An MJCF chain of n hinges with a motor each."""
    body = "".join(f'<body name="b{i}" pos="0 0 0.1"><joint name="j{i}" axis="0 1 0" range="-1 1"/>'
                   f'<geom type="capsule" size="0.01" fromto="0 0 0 0 0 0.1" mass="0.1"/>' for i in range(n))
    motors = "".join(f'<motor joint="j{i}" ctrlrange="-10 10" ctrllimited="true"/>' for i in range(n))
    path.write_text(f"<mujoco><worldbody>{body}{'</body>' * n}</worldbody><actuator>{motors}</actuator></mujoco>")
    return path


def test_an_arm_of_more_joints_than_init_handles_is_one_line(tmp_path, capsys):
    from blf_mujoco import starter

    arm = _chain(tmp_path / "snake.xml", starter.MAX_JOINTS + 1)
    assert cli.main(["init", str(arm)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"MODEL: the arm has {starter.MAX_JOINTS + 1} joints" in err
    names = ",".join(f"j{i}" for i in range(starter.MAX_JOINTS + 1))
    assert cli.main(["init", str(arm), "--joints", names]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--joints: 101 joints" in err and "at most 100" in err
    assert cli.main(["init", str(arm), "--joints", "j0,j1"]) == 0  # a chain of 2 out of the 101
    assert 'joints = ["j0", "j1"]' in capsys.readouterr().out
