"""Learning measured off the trajectory (docs/outputs.md, "Learning off the trajectory"): M^-1 e3
with the plant's true M for scoring, the held-out set over D, the least-squares floor of the
approximator, the distance of theta to its best fit, and the excitation per field."""

import numpy as np
import pytest

from blf_mujoco import runner, scenario

_TIMING = {"wall_time_s", "realtime_factor", "engine", "nn_time_share"}


def _run(name, overrides, engine="auto"):
    return runner.run_scenario(scenario.load(name, overrides + [f'sim.engine="{engine}"']), None)[1]


# ------------------------------------------------------------------ M^-1 e3 with the true M
def test_true_m_minv_e3_is_the_nominal_one_without_model_error():
    r = _run("paper_one_link_corrected", ["sim.t_end=2", "metrics.settle_time=1"])
    s, m = r.series, r.metrics
    np.testing.assert_array_equal(s["minv_e3_true"], s["minv_e3"])
    assert m["rms_f_tilde_eff_true_m_settled"] == m["rms_f_tilde_eff_settled"]
    assert m["rms_f_u_tilde_eff_settled"] == m["rms_f_tilde_eff_settled"]


def test_true_m_minv_e3_differs_under_model_error_and_is_m_inverse_e3():
    r = _run("paper_one_link_corrected", ["sim.t_end=2", "metrics.settle_time=1", "nominal.mass_scale=0.8"])
    s, m = r.series, r.metrics
    e3, true, nominal = s["e3"][:, 0], s["minv_e3_true"][:, 0], s["minv_e3"][:, 0]
    live = np.abs(e3) > 1e-6
    assert live.sum() > 100
    # one link: M is a scalar; the nominal model is 0.8 x the plant, so M_n^-1 e3 = M^-1 e3 / 0.8
    np.testing.assert_allclose(nominal[live], true[live] / 0.8, rtol=1e-9)
    assert m["rms_f_tilde_eff_true_m_settled"] != m["rms_f_tilde_eff_settled"]


def test_true_m_minv_e3_is_the_same_in_both_engines_under_model_error():
    ov = ["sim.t_end=1.5", "metrics.settle_time=0.5", "nominal.mass_scale=0.8", "plant.payload.mass=0.3",
          "plant.payload.t_on=0.7"]
    py, cc = _run("two_link_sine", ov, "python"), _run("two_link_sine", ov, "compiled")
    np.testing.assert_array_equal(py.series["minv_e3_true"], cc.series["minv_e3_true"])
    for key in ("rms_f_tilde_eff_true_m_settled", "rms_f_u_tilde_eff_settled"):
        assert py.metrics[key] == cc.metrics[key]


def test_controllers_without_e3_neither_compute_nor_record_it():
    r = _run("paper_one_link_corrected", ["sim.t_end=0.5", 'controller={kind="pd", kp=25.0, kd=10.0}'])
    assert "minv_e3_true" not in r.series and "rms_f_tilde_eff_true_m_settled" not in r.metrics


# ------------------------------------------------------------------ [metrics.learning]
from blf_mujoco import build as build_mod  # noqa: E402
from blf_mujoco import learning  # noqa: E402
from blf_mujoco.approximators.lwnn import LocallyWeightedNN, paper13_centers  # noqa: E402
from blf_mujoco.approximators.rbf import GaussianRBF  # noqa: E402
from blf_mujoco.errors import ScenarioError  # noqa: E402
from blf_mujoco.recording import Layout  # noqa: E402

_ON = "metrics.learning={points=64}"


def _setup(name, overrides):
    return build_mod.build(scenario.resolve(scenario.load(name, overrides)))


@pytest.mark.parametrize("name", ["paper_one_link_corrected", "panda_sine"])
def test_the_held_out_set_is_fixed_whatever_the_run_seed(name):
    box = ['initial.random="box"', 'controller={kind="pd", kp=25.0, kd=10.0}']
    sa, sb = _setup(name, [_ON, "scenario.seed=1"] + box), _setup(name, [_ON, "scenario.seed=7"] + box)
    assert not np.array_equal(sa.q0, sb.q0)  # the runs' own draws differ
    a, b = learning.LearningScorer(sa, None, learning_cfg(64)), learning.LearningScorer(sb, None, learning_cfg(64))
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.f, b.f)
    res = scenario.resolve(scenario.load(name))
    assert np.all(np.abs(a.X[:, :res.n] - res.q_center) <= res.b1 + 1e-12)  # inside D
    assert np.all(np.abs(a.X[:, res.n:]) <= res.b2 + 1e-12)


def learning_cfg(points, seed=0):
    from blf_mujoco.scenario.config import LearningCfg

    return LearningCfg(points=points, seed=seed)


def test_the_option_changes_no_figure_of_the_run_and_reports_per_period():
    ov = ["sim.t_end=13", "metrics.settle_time=1"]
    off, on = _run("two_link_sine", ov), _run("two_link_sine", ov + [_ON])
    for key in off.series:
        np.testing.assert_array_equal(off.series[key], on.series[key], err_msg=key)
    for key, value in off.metrics.items():
        if key not in _TIMING:
            np.testing.assert_equal(on.metrics[key], value)
    m = on.metrics
    periods = len(m["rms_e1_by_period"])
    assert periods == 3 and m["learning_points"] == 2**4 and m["learning_set"] == "grid 2^4"
    for key in ("learning_f_ratio_by_period", "learning_f_u0_ratio_by_period", "learning_floor_ratio_by_period",
                "learning_theta_distance_by_period", "excitation_fields_visited_by_period",
                "excitation_fields_full_rank_by_period", "excitation_lambda_min_median_by_period"):
        assert len(m[key]) == periods, key
    # the floor is the best the network can do: never worse than what it does
    assert all(fl <= fr + 1e-9 for fl, fr in zip(m["learning_floor_ratio_by_period"], m["learning_f_ratio_by_period"]))
    assert m["learning_f_u0_ratio_by_period"] == m["learning_f_ratio_by_period"]  # no model error


def test_both_engines_give_the_same_learning_metrics_under_model_error():
    ov = ["sim.t_end=13", "metrics.settle_time=1", _ON, "nominal.mass_scale=0.8"]
    py, cc = _run("two_link_sine", ov, "python"), _run("two_link_sine", ov, "compiled")
    keys = [k for k in cc.metrics if k.startswith(("learning", "excitation"))]
    assert len(keys) >= 10
    for k in keys:
        np.testing.assert_equal(py.metrics[k], cc.metrics[k])
    assert cc.metrics["learning_f_u0_ratio_by_period"] != cc.metrics["learning_f_ratio_by_period"]


def _net(n_out=1):
    return LocallyWeightedNN(paper13_centers(), n_out, mu=1.5, eta=1.0, c_theta=10.0)


def _affine(X):
    return np.stack([1.0 + 2.0 * X[:, 0] - 0.5 * X[:, 1]], axis=1)


def test_the_design_matrix_is_the_networks_own_evaluation():
    rng = np.random.default_rng(3)
    net = _net(2)
    net.theta_buf[:] = rng.uniform(-1, 1, net.theta_buf.shape)
    X = rng.uniform(-1.2, 1.2, (50, 2))
    form = learning.LWNNForm(net)
    mine = form.design(X) @ form.theta()
    theirs = np.array([net.evaluate(x, np.zeros(2)).copy() for x in X])
    np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-12)
    rbf = GaussianRBF(paper13_centers(), 2, width=0.7, gamma=1.0, c_w=3.0)
    rbf.W_buf[:] = rng.uniform(-1, 1, rbf.W_buf.shape)
    form = learning.RBFForm(rbf)
    theirs = np.array([rbf.evaluate(x, np.zeros(2)).copy() for x in X])
    np.testing.assert_allclose(form.design(X) @ form.theta(), theirs, rtol=1e-12, atol=1e-12)


def test_the_floor_of_a_network_that_can_represent_f_is_zero_and_theta_star_is_at_distance_zero():
    net = _net()
    X, _ = learning.held_out_set([1.0], [1.0], [0.0], 400, 0)
    F = _affine(X)  # a local linear model per field represents an affine f exactly (sum wbar = 1)
    form = learning.LWNNForm(net)
    Phi = form.design(X)
    star = learning.best_fit(Phi, F, form.bound)
    assert learning._ratio(F - Phi @ star, F) < 1e-8
    net.theta_buf[:13] = star.reshape(13, 3, 1)
    dist, ident = learning.identified_distance(Phi, form.theta(), star)
    assert dist == 0.0 and ident == 1.0
    dist, _ = learning.identified_distance(Phi, np.zeros_like(star), star)
    assert dist == pytest.approx(1.0)
    # a box that holds theta* away from it: the floor is no longer 0
    assert learning._ratio(F - Phi @ learning.best_fit(Phi, F, 0.5), F) > 0.05


def test_excitation_counts_on_a_hand_made_trajectory():
    # two fields far apart; rows: X held at field 0's centre (its regressor [1, 0, 0]: rank 1), then
    # X circling field 1's centre (full rank); no row near a third field
    net = LocallyWeightedNN(np.array([[-0.8, 0.0], [0.8, 0.0], [0.0, 5.0]]), 1, mu=0.5, eta=1.0, c_theta=1.0)
    layout = Layout(1, ("f_hat",))
    rows = np.zeros((400, layout.width))
    t = np.arange(200) * 0.05
    rows[:200, layout.slices["q_meas"]] = -0.8
    rows[200:, layout.slices["q_meas"]] = (0.8 + 0.2 * np.cos(t))[:, None]
    rows[200:, layout.slices["qd_meas"]] = (0.2 * np.sin(t))[:, None]
    rows[:, layout.slices["n_fields"]] = 3
    G, work = np.zeros((3, 3, 3)), (np.zeros(3), np.zeros(3, dtype=np.int64))
    sl = layout.slices
    learning._lwnn_gram(rows, sl["q_meas"].start, sl["qd_meas"].start, sl["n_fields"], sl["f_hat"].start,
                        0.01, net.offset, net.scale, net.centers_buf, net.mu2, G, *work)
    np.testing.assert_allclose(G[0], np.diag([2.0, 0.0, 0.0]))  # 200 rows x 0.01 s, wbar = 1
    visited, full, lam = learning.gram_summary(G, 4.0)
    assert (visited, full) == (2, 1)
    assert lam == pytest.approx(np.median([0.0, np.linalg.eigvalsh(G[1])[0]]) / 4.0)
    # a field allocated later (n_fields) is not counted before it existed; a NaN f_hat row is skipped
    rows[200:, sl["n_fields"]] = 1
    rows[0, sl["f_hat"]] = np.nan
    G[:] = 0.0
    learning._lwnn_gram(rows, sl["q_meas"].start, sl["qd_meas"].start, sl["n_fields"], sl["f_hat"].start,
                        0.01, net.offset, net.scale, net.centers_buf, net.mu2, G, *work)
    assert G[0, 0, 0] == pytest.approx(1.99) and learning.gram_summary(G, 4.0)[:2] == (1, 0)


@pytest.mark.parametrize("value,key", [("{points=8}", "metrics.learning.points"),
                                       ("{points=512, grid=3}", "metrics.learning"),
                                       ("{seed=-1}", "metrics.learning.seed"),
                                       ("true", "metrics.learning")])
def test_the_option_is_validated_in_one_line(value, key):
    with pytest.raises(ScenarioError) as err:
        scenario.load("paper_one_link_corrected", [f"metrics.learning={value}"])
    assert key in str(err.value) and "\n" not in str(err.value)


def test_a_reference_without_a_period_is_refused_before_the_run():
    with pytest.raises(ScenarioError, match="metrics.learning") as err:
        _setup("paper_one_link_corrected", [_ON, 'reference={kind="setpoint", value=0.4}'])
    assert "\n" not in str(err.value)


def test_an_approximator_without_a_linear_form_is_scored_for_generalisation_only():
    m = _run("paper_one_link_corrected", ["sim.t_end=35", _ON, 'controller.approximator={kind="none"}']).metrics
    assert m["learning_f_ratio_by_period"] == [1.0, 1.0]  # f_hat = 0
    assert m["learning_best_fit"].startswith("unavailable") and "learning_floor_ratio_by_period" not in m
    m = _run("paper_one_link_corrected", ["sim.t_end=1", _ON, 'controller={kind="pd", kp=25.0, kd=10.0}']).metrics
    assert m["learning_best_fit"] == "unavailable: the controller has no approximator"
