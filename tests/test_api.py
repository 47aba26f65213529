"""``blf_mujoco.run``: the way to script experiments (a path, a shipped name or a dict)."""

import tomllib

import numpy as np
import pytest

import blf_mujoco
from blf_mujoco import scenario
from blf_mujoco.errors import ScenarioError

SHORT = ["sim.t_end=0.5", "metrics.settle_time=0.1"]


def test_run_by_name_by_path_and_by_dict_give_the_same_run(tmp_path):
    by_name = blf_mujoco.run("paper_one_link", SHORT)
    path = scenario.locate("paper_one_link")
    by_path = blf_mujoco.run(path, SHORT)
    table = tomllib.loads(path.read_text())
    by_dict = blf_mujoco.run(table, SHORT)
    assert by_name.status == by_path.status == by_dict.status == "ok"
    for r in (by_path, by_dict):
        np.testing.assert_array_equal(r.series["e1"], by_name.series["e1"])
        assert r.metrics["rms_e1"] == by_name.metrics["rms_e1"]
    assert table == tomllib.loads(path.read_text())  # the caller's dict is not changed


def test_run_writes_the_folder_when_asked(tmp_path):
    r = blf_mujoco.run("paper_one_link", SHORT, out=tmp_path / "run")
    assert (tmp_path / "run" / "metrics.json").is_file() and len(r.series["t"]) == r.metrics["steps"] == 500


def test_invalid_input_raises_one_line_before_anything_runs(tmp_path):
    with pytest.raises(ScenarioError, match=r"<dict> \(with --set controller.k1=-1\): controller.k1"):
        blf_mujoco.run(tomllib.loads(scenario.locate("paper_one_link").read_text()), ["controller.k1=-1"],
                       out=tmp_path / "run")
    with pytest.raises(ScenarioError, match="cannot read"):
        blf_mujoco.run("no_such_scenario")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("kwargs,key", [
    ({"overrides": [1]}, "overrides[0]"),
    ({"overrides": ["sim.t_end=0.5", None]}, "overrides[1]"),
    ({"overrides": 5}, "overrides"),
    ({"overrides": {"sim.t_end": 1.0}}, "overrides"),
    ({"out": 5}, "out"),
    ({"out": b"runs/x"}, "out"),
    ({"out": ""}, "out"),
    ({"scenario": None}, "scenario"),
    ({"scenario": 42}, "scenario"),
    ({"scenario": b"paper_one_link"}, "scenario"),
])
def test_arguments_of_the_wrong_type_are_scenario_errors(kwargs, key, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    kwargs = {"scenario": "paper_one_link", **kwargs}
    with pytest.raises(ScenarioError) as e:
        blf_mujoco.run(**kwargs)
    assert str(e.value).startswith(f"blf_mujoco.run: {key}: ") and "\n" not in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_one_override_may_be_a_plain_string():
    table = tomllib.loads(scenario.locate("paper_one_link").read_text())
    table["sim"]["t_end"] = 0.05
    one = blf_mujoco.run(table, "metrics.settle_time=0.01")  # one string: one override, not 25 characters
    assert one.status == "ok" and one.metrics["steps"] == 50 and one.metrics["settle_time"] == 0.01
    with pytest.raises(ScenarioError, match=r"paper_one_link\.toml: overrides: apply to a path"):
        blf_mujoco.run(scenario.load("paper_one_link"), "sim.t_end=0.05")
