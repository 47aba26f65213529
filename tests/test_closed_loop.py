"""Closed-loop tests on the paper's one-link scenarios."""

import json

import numpy as np

from blf_mujoco import cli, runner, scenario


def _run(root, name, overrides=()):
    scn = scenario.load(root / "scenarios" / f"{name}.toml", list(overrides))
    return runner.run_scenario(scn, None)


def test_paper_scenario_keeps_every_constraint_and_tracks(root):
    res, r = _run(root, "paper_one_link", ["sim.t_end=12"])
    m = r.metrics
    assert m["status"] == "ok", m["stop_reason"]
    assert all(sum(v) == 0 for v in m["violations"].values()), m["violations"]
    assert min(min(v) for v in m["min_margin"].values()) > 0.1
    # Tracks, but not to zero: c_theta = 0.5 saturates the NN (docs/errata.md#e5).
    assert m["max_abs_e1_settled"][0] < 0.1
    assert m["theta_at_bound_fraction"] > 0.5


def test_corrected_scenario_tracks_and_learns_f(root):
    res, r = _run(root, "paper_one_link_corrected", ["sim.t_end=12"])
    m = r.metrics
    assert m["status"] == "ok"
    assert m["rms_e1_settled"][0] < 0.005
    assert m["max_abs_e1_settled"][0] < 0.025
    assert m["rms_f_tilde_settled"][0] < 0.1 * m["rms_f_settled"][0]
    s = r.series
    early = np.abs(s["f"] - s["f_hat"])[s["t"] < 0.5].mean()
    late = np.abs(s["f"] - s["f_hat"])[s["t"] > 8].mean()
    assert late < 0.1 * early


def test_learning_beats_the_no_nn_ablation(root):
    _, with_nn = _run(root, "paper_one_link_corrected", ["sim.t_end=12"])
    _, no_nn = _run(root, "paper_one_link_corrected",
                    ["sim.t_end=12", 'controller.approximator={kind="none"}'])
    assert with_nn.metrics["rms_e1_settled"][0] < 0.2 * no_nn.metrics["rms_e1_settled"][0]


def test_same_scenario_and_seed_give_identical_results(root):
    _, a = _run(root, "paper_one_link", ["sim.t_end=2.5"])
    _, b = _run(root, "paper_one_link", ["sim.t_end=2.5"])
    for k in a.series:
        np.testing.assert_array_equal(a.series[k], b.series[k])


def test_a_breach_ends_the_run_with_its_status_and_keeps_the_logs(root, tmp_path):
    # A setpoint far from q(0) with tight barriers and a torque-starved motor: e2 hits k2.
    out = tmp_path / "run"
    rc = cli.main(["run", str(root / "scenarios" / "paper_one_link.toml"), "--out", str(out), "--quiet",
                   "--set", "constraints.tau_d=2.0", "--set", "sim.t_end=5"])
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 3 and m["status"] == "breakdown" and m["failures"]["breakdown"]
    assert m["stop_reason"] and "barrier" in m["stop_reason"]
    assert m["breakdown_time"] == m["t_end"] - 0.001 and m["breakdown_steps"] == 1
    assert m["steps"] < m["steps_planned"]
    ts = np.load(out / "timeseries.npz")
    assert len(ts["t"]) == m["steps"] and np.isnan(ts["tau_cmd"][-1]).all()
    assert (out / "fig1a_errors.png").is_file()


def test_a_command_beyond_tau_d_is_saturation_not_a_failure(root):
    _, r = _run(root, "paper_one_link", ["constraints.tau_d=6.0", "sim.t_end=3"])
    m = r.metrics
    assert m["saturation_steps"][0] > 0 and m["saturated_fraction"][0] > 0 and m["saturation_max_excess"][0] > 0
    assert m["status"] == "ok" and not m["failed"]  # the motor clamps it: the state never left the box
    assert m["violations"] == {"q": [0], "qd": [0]}
    # The case: computed torque commands 10.48 N m for 10 steps where the motor gives 10.
    _, c = _run(root, "paper_one_link", ['controller={kind="ctc",kp=25.0,kd=10.0}', "sim.t_end=3"])
    assert c.metrics["status"] == "ok" and c.metrics["saturation_steps"] == [10]
    assert abs(c.metrics["saturation_max_excess"][0] - 0.48) < 0.01


def test_full_horizon_reproduction_claims(root):
    """The paper's horizon (10 pi s): what docs/reproduction.md reports."""
    _, pub = _run(root, "paper_one_link")
    _, cor = _run(root, "paper_one_link_corrected")
    assert pub.metrics["status"] == cor.metrics["status"] == "ok"
    assert cor.metrics["max_abs_e1_settled"][0] < 0.025
    assert all(sum(v) == 0 for m in (pub.metrics, cor.metrics) for v in m["violations"].values())
    assert pub.metrics["max_abs_e1_settled"][0] > 0.025  # as published, e1 does not get near 0
