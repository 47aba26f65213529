"""``blf-mujoco init MODEL``: a starter scenario that runs without violating anything, on every arm."""

import pytest

from blf_mujoco import cli, models, runner, scenario

BUILT_IN = [m for m in models.model_names() if models.get_model(m).build.__module__.startswith("blf_mujoco")]


@pytest.mark.parametrize("name", BUILT_IN)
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
