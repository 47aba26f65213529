"""Composite adaptation (Slotine-Li, approximators/composite.py, docs/composite.md): the discrete scheme (C1)-(C4)
identifies what it should, the options are validated, the per-period report is consistent, and in
closed loop it lowers rms(f - f_hat) against the paper's update."""

import numpy as np
import pytest

from blf_mujoco import compare, runner, scenario
from blf_mujoco.approximators.composite import CompositeParams
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.approximators.rbf import GaussianRBF
from blf_mujoco.errors import ScenarioError

DT = 1e-3
COMPOSITE = "controller.approximator.composite={gain=500.0, bandwidth=50.0}"


def _identify(net, c, steps=3000, seed=0):
    """Feed ``net`` the plant q'' = c + b (b random, Euler-integrated at DT) at a fixed X where its
    regressor is constant; the tracking signal xi is 0, so only the prediction error teaches."""
    rng = np.random.default_rng(seed)
    n = len(c)
    qd, X, out, zero = np.zeros(n), np.zeros(2 * n), np.zeros(n), np.zeros(n)
    for _ in range(steps):
        b = rng.normal(size=n)
        net.evaluate(X, out)
        net.observe(qd, b)
        net.update(zero, DT)
        qd = qd + DT * (c + b)  # the velocity this period's torque produces
    net.evaluate(X, out)
    return out


@pytest.mark.parametrize("kind", ["lwnn", "rbf"])
def test_prediction_error_identifies_a_constant_f_exactly(kind):
    """With Psi constant, (C3) is eps = (c - theta) Psi_f exactly (both sides filtered alike), so
    theta converges to c geometrically: the discretisation adds no bias."""
    c = np.array([-9.81, 3.5])
    p = CompositeParams(gain=500.0, bandwidth=50.0)
    if kind == "lwnn":
        net = LocallyWeightedNN(np.zeros((1, 4)), n_out=2, mu=10.0, eta=1.0, c_theta=100.0, composite=p, dt=DT)
    else:
        net = GaussianRBF(np.zeros((1, 4)), n_out=2, width=1.0, gamma=1.0, c_w=100.0, composite=p, dt=DT)
    out = _identify(net, c)
    np.testing.assert_allclose(out, c, rtol=1e-9)
    assert np.max(np.abs(net.composite.eps)) < 1e-9


def test_projection_still_bounds_every_parameter():
    p = CompositeParams(gain=1000.0, bandwidth=100.0)
    net = LocallyWeightedNN(np.zeros((1, 2)), n_out=1, mu=10.0, eta=1.0, c_theta=2.0, composite=p, dt=DT)
    out = _identify(net, np.array([-50.0]))
    assert out[0] == pytest.approx(-2.0) and np.abs(net.theta).max() <= 2.0


def _build(name, overrides):
    return runner.build(scenario.resolve(scenario.load(name, overrides)))


@pytest.mark.parametrize("table,key", [
    ("{gain=1500.0, bandwidth=50.0}", "controller.approximator.composite.gain"),  # gain dt > 1
    ("{gain=500.0, bandwidth=600.0}", "controller.approximator.composite.bandwidth"),  # bandwidth dt > 0.5
    ("{gain=500.0}", "controller.approximator.composite.bandwidth"),  # missing
    ("{gain=500.0, bandwidth=50.0, gian=1.0}", "controller.approximator.composite.gian"),  # unknown key
    ("{gain=-1.0, bandwidth=50.0}", "controller.approximator.composite.gain"),
])
@pytest.mark.parametrize("approx", ["lwnn", "rbf"])
def test_bad_composite_tables_name_their_key(table, key, approx):
    with pytest.raises(ScenarioError) as exc:
        _build("paper_one_link", [f'controller.approximator={{kind="{approx}", composite={table}}}'])
    assert exc.value.key == key


def test_f_u_is_f_without_model_error_and_differs_with_it():
    """f_u = q'' - M_n^-1 tau_a (what f_hat can learn) equals the plant's f when the nominal model
    is the plant's, and is about 1.2 f when the plant is 20 % heavier."""
    _, r = runner.run_scenario(scenario.load("two_link_sine", ["sim.t_end=1.0", "metrics.settle_time=0.2"]), None)
    s = r.series
    np.testing.assert_allclose(s["qdd"] - s["minv_tau"], s["f"], atol=1e-9 * np.abs(s["f"]).max())
    _, r = runner.run_scenario(scenario.load("panda_model_error", ["sim.t_end=1.0", "metrics.settle_time=0.2"]), None)
    m = r.metrics
    ratio = np.array(m["rms_f_u_settled"]) / np.array(m["rms_f_settled"])
    assert np.all((ratio > 1.1) & (ratio < 1.3)), ratio


def test_per_period_report_and_parameter_change():
    over = ["sim.t_end=3.0", "reference.omega=3.0"]  # P = 2.09 s: one whole period and a partial one
    _, r = runner.run_scenario(scenario.load("two_link_sine", over + [COMPOSITE]), None)
    m = r.metrics
    periods = len(m["rms_e1_by_period"])
    assert periods == 2
    for key in ("rms_f_tilde_by_period", "rms_f_by_period", "rms_f_u_tilde_by_period"):
        assert len(m[key]) == periods and len(m[key][0]) == 2
    for key in ("f_tilde_ratio_by_period", "f_u_tilde_ratio_by_period", "param_change_by_period"):
        assert len(m[key]) == periods
    assert m["param_change_by_period"][0] == 1.0  # from theta = 0
    assert 0 < m["param_change_by_period"][1] < 1
    f_t, f = np.array(m["rms_f_tilde_by_period"][0]), np.array(m["rms_f_by_period"][0])
    # the pooled ratio from the per-joint rms (equal counts per joint)
    assert m["f_tilde_ratio_by_period"][0] == pytest.approx(np.sqrt((f_t**2).sum() / (f**2).sum()))
    _, r = runner.run_scenario(scenario.load("two_link_sine", over + ['controller.approximator={kind="none"}']), None)
    assert "param_change_by_period" not in r.metrics  # nothing adapts


def test_composite_lowers_f_tilde_against_the_paper_update():
    """Two-link sinusoid, three periods: the paper's update leaves rms(f - f_hat) near rms(f) (e3
    carries f, docs/errata.md#o2); composite adaptation brings it down and tracks better."""
    over = ["sim.t_end=18.85", "metrics.settle_time=2"]
    _, paper = runner.run_scenario(scenario.load("two_link_sine", over), None)
    _, comp = runner.run_scenario(scenario.load("two_link_sine", over + [COMPOSITE]), None)
    assert paper.status == comp.status == "ok"
    p, c = paper.metrics["f_tilde_ratio_by_period"], comp.metrics["f_tilde_ratio_by_period"]
    assert p[-1] > 0.5 and c[-1] < 0.1, (p, c)
    assert max(comp.metrics["rms_e1_settled"]) < max(paper.metrics["rms_e1_settled"])


def test_composite_rbf_learns_in_closed_loop():
    over = ["sim.t_end=10", "metrics.settle_time=2", "reference.omega=1.0", "reference.amplitude=0.3"]
    rbf = 'controller.approximator={kind="rbf", grid_points=3, gamma=100.0, c_w=20.0%s}'
    _, paper = runner.run_scenario(scenario.load("paper_one_link_corrected", over + [rbf % ""]), None)
    _, comp = runner.run_scenario(scenario.load("paper_one_link_corrected",
                                                over + [rbf % ", composite={gain=500.0, bandwidth=50.0}"]), None)
    p, c = paper.metrics["rms_f_tilde_settled"][0], comp.metrics["rms_f_tilde_settled"][0]
    assert c < 0.5 * p, (p, c)


def test_blf_composite_preset():
    scn = scenario.load("panda_sine")
    e, = compare.entries(scn, ["blf_composite"])
    a = e.res.controller.model_dump()["approximator"]  # written back as the table given
    assert a["kind"] == "lwnn" and a["layout"] == "online"
    assert a["composite"] == {"gain": compare.COMPOSITE_GAIN, "bandwidth": compare.COMPOSITE_BANDWIDTH}
    scn = scenario.load("paper_one_link", ["sim.timestep=0.01"])  # dt = 10 ms: both are capped
    e, = compare.entries(scn, ["blf_composite"])
    assert e.res.controller.model_dump()["approximator"]["composite"] == {"gain": pytest.approx(50.0), "bandwidth": pytest.approx(10.0)}


def _synthetic_arm(paper_e1, comp_e1, comp_f, oracle_e1, held=(0.5, 0.5), ident=(1.0, 1.0)):
    """One arm's runs as the generator stores them, two periods, one joint."""
    def run(e1, f, h):
        return {"rms_e1_by_period": [[v] for v in e1], "f_tilde_ratio_by_period": list(f),
                "f_u_tilde_ratio_by_period": list(f), "learning_f_ratio_by_period": list(h),
                "learning_identified_fraction_by_period": list(ident)}
    return {"period": 1.0, "gains": {}, "runs": {
        "blf_lwnn": run(paper_e1, [0.3, 0.3], held), "blf_composite": run(comp_e1, comp_f, (0.4, 0.6)),
        "ctc_oracle": {"rms_e1_by_period": [[v] for v in oracle_e1]}}}


def test_per_period_claim_counts_come_from_the_metrics():
    """experiments/composite.py counts each claim at each period from the runs' metrics: change a
    metric and the count changes; a missing period or a held-out set that identifies nothing is
    undecided, not a pass or a fail."""
    from blf_mujoco.experiments import composite as cp

    results = {
        "a": _synthetic_arm([1.0, 1.0], [0.5, 2.0], [0.05, 0.2], [0.2, 0.2]),
        "b": _synthetic_arm([1.0, 1.0], [0.9, 0.9], [0.05, 0.05], [0.5, 0.5], ident=(0.0, 0.0)),
        "c": _synthetic_arm([1.0, 1.0], [1.5], [0.5], [0.1, 0.1]),  # ended in period 1
    }
    counts = dict(cp.claim_counts(results, "blf_composite", 2))
    assert set(counts) == {text for text, *_ in cp.CLAIMS}
    better = counts["better tracking (worst-joint rms e1) than the paper's update"]
    assert better == [(["a", "b"], ["c"], []), (["b"], ["a"], ["c"])]
    ratio = counts["rms(f - f_hat) / rms(f) <= 0.1"]
    assert ratio == [(["a", "b"], ["c"], []), (["b"], ["a"], ["c"])]
    oracle = counts["tracking within 3x of the oracle"]
    assert oracle == [(["a", "b"], ["c"], []), (["b"], ["a"], ["c"])]  # 0.5 <= 0.6, 0.9 <= 1.5, 1.5 > 0.3; 2 > 0.6
    held = counts["lower held-out f ratio than the paper's update (off the trajectory)"]
    assert held == [(["a", "c"], [], ["b"]), ([], ["a", "c"], ["b"])]
    results["a"]["runs"]["blf_composite"]["rms_e1_by_period"][1] = [0.9]  # now better at period 2
    assert dict(cp.claim_counts(results, "blf_composite", 2))[
        "better tracking (worst-joint rms e1) than the paper's update"][1] == (["a", "b"], [], ["c"])
    # the page's headline is those counts, per period
    text = "\n".join(cp.claim_tables(results, 2, ["blf_composite"]))
    assert "| better tracking (worst-joint rms e1) than the paper's update | 2/3 (not: c) | 2/3 (undecided: c) |" in text
    assert "- rms(f - f_hat) / rms(f) <= 0.1: 2, 1 of 3 (periods 1-2): all 3 at no period;" in text
