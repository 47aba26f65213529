"""``blf-mujoco init MODEL``: a starter scenario that runs without violating anything, on every arm."""

import pytest

from blf_mujoco import cli, models, runner, scenario

#: Every registered arm that needs no parameters (``file`` needs a file).
ARMS = [m for m in models.model_names() if models.get_model(m).build.__module__.startswith("blf_mujoco") and m != "file"]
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
