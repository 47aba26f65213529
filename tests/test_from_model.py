"""``[constraints] from_model``: the constraint box from the model's own limits."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from blf_mujoco import arms, runner, scenario
from blf_mujoco.errors import ScenarioError


def _urdf_limits(name):
    """The shipped arm's URDF <limit> of each of its joints, read here without the importer."""
    arm = arms.shipped_arms()[name]
    root = ET.parse(arms.erd.package_root() / arm.urdf).getroot()
    limit = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    return {k: np.array([float(limit[j].get(k)) for j in arm.joints]) for k in ("lower", "upper", "velocity", "effort")}


def _resolve(name, overrides):
    return scenario.resolve(scenario.load(name, overrides))


def test_bounds_are_fractions_of_the_urdf_limits_and_explicit_values_override():
    lim = _urdf_limits("panda")
    res = _resolve("panda_sine", ['constraints={from_model={position=0.8, velocity=0.5, torque=0.9}}'])
    np.testing.assert_allclose(res.q_center, 0.5 * (lim["lower"] + lim["upper"]))
    np.testing.assert_allclose(res.b1, 0.8 * 0.5 * (lim["upper"] - lim["lower"]))
    np.testing.assert_allclose(res.b2, 0.5 * lim["velocity"])
    np.testing.assert_allclose(res.tau_d, 0.9 * lim["effort"])
    res = _resolve("panda_sine", ['constraints={from_model={}, tau_d=20.0}'])
    np.testing.assert_allclose(res.tau_d, 20.0)  # the explicit number wins
    np.testing.assert_allclose(res.b2, lim["velocity"])  # the default fraction is 1


def test_a_limit_the_model_does_not_give_names_the_key_to_give(tmp_path):
    with pytest.raises(ScenarioError, match=r"constraints\.b2: the model gives no velocity limit for joint 'joint1'"):
        _resolve("paper_one_link", ['constraints={from_model={}, b1=1.0, tau_d=10.0}'])
    with pytest.raises(ScenarioError, match=r"constraints\.b1: missing required key"):
        _resolve("paper_one_link", ['constraints={b2=1.0, tau_d=10.0}'])


def test_the_resolved_scenario_states_the_bounds_and_reruns_the_same(tmp_path):
    ov = ['constraints={from_model={position=0.9}}', "sim.t_end=1.5", "metrics.settle_time=1"]
    a = runner.run_scenario(scenario.load("panda_sine", ov), tmp_path / "a")[1]
    text = (tmp_path / "a" / "scenario.toml").read_text()
    assert "b1 = [" in text and "tau_d = [87.0" in text
    b = runner.run_scenario(scenario.load(tmp_path / "a" / "scenario.toml"), None)[1]
    assert a.status == b.status == "ok" and a.metrics["rms_e1"] == b.metrics["rms_e1"]
