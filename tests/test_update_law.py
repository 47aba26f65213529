"""Ablations of the learning update (issue 19 item 3): sigma- and e-modification
(approximators/leakage.py, (L1)-(L2)) and Pan-Yu composite learning with interval excitation
(approximators/composite_learning.py, (P1)-(P5)): their maths, their validation, the presets."""

import numpy as np
import pytest

from blf_mujoco import compare, presets, runner, scenario
from blf_mujoco.approximators.composite_learning import CompositeLearningParams
from blf_mujoco.approximators.leakage import LeakageParams
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.approximators.rbf import GaussianRBF
from blf_mujoco.errors import ScenarioError

DT = 1e-3
ETA = 50.0


def _lwnn(leakage=None, learning=None, centers=None, mu=10.0, c_theta=100.0, eta=ETA):
    centers = np.zeros((1, 4)) if centers is None else np.asarray(centers, dtype=float)
    return LocallyWeightedNN(centers, n_out=2, mu=mu, eta=eta, c_theta=c_theta, dt=DT,
                             leakage=None if leakage is None else LeakageParams(**leakage),
                             composite_learning=None if learning is None else CompositeLearningParams(**learning))


# ------------------------------------------------------------------ leakage (L1)-(L2)
def test_sigma_modification_pulls_theta_to_zero_at_rate_sigma_eta():
    net = _lwnn({"kind": "sigma", "sigma": 0.1})
    rng = np.random.default_rng(0)
    net.theta[:] = rng.uniform(-50, 50, size=net.theta.shape)
    theta0 = net.theta.copy()
    X, out, xi = np.zeros(4), np.zeros(2), np.zeros(2)
    steps = 2000
    for _ in range(steps):
        net.evaluate(X, out)
        net.update(xi, DT)
    np.testing.assert_allclose(net.theta, theta0 * np.exp(-0.1 * ETA * steps * DT), rtol=1e-12)


def test_e_modification_leaks_with_the_error_only():
    net = _lwnn({"kind": "e", "sigma": 0.2})
    net.theta[:] = 3.0
    X_out, out = np.full(4, 100.0), np.zeros(2)  # outside every field: the gradient term is 0
    net.evaluate(X_out, out)
    net.update(np.zeros(2), DT)
    assert np.all(net.theta == 3.0)  # xi = 0: no leakage
    xi = np.array([3.0, 4.0])  # ||xi|| = 5
    for _ in range(500):
        net.evaluate(X_out, out)
        net.update(xi, DT)
    np.testing.assert_allclose(net.theta, 3.0 * np.exp(-0.2 * ETA * 5.0 * 500 * DT), rtol=1e-12)


def test_rbf_leakage_is_the_same_flow():
    W0 = np.array([[2.0, -1.0]])
    net = GaussianRBF(np.zeros((1, 4)), n_out=2, width=0.1, gamma=ETA, c_w=100.0,
                      leakage=LeakageParams(kind="sigma", sigma=0.1))
    net.W[:] = W0
    out = np.zeros(2)
    for _ in range(1000):
        net.evaluate(np.full(4, 50.0), out)  # S = 0 far away
        net.update(np.zeros(2), DT)
    np.testing.assert_allclose(net.W, W0 * np.exp(-0.1 * ETA * 1.0), rtol=1e-12)


def test_leakage_keeps_the_projection():
    net = _lwnn({"kind": "e", "sigma": 0.01}, c_theta=0.5)
    out = np.zeros(2)
    for _ in range(2000):
        net.evaluate(np.zeros(4), out)
        net.update(np.array([1e3, -1e3]), DT)
    assert np.abs(net.theta).max() <= 0.5


# ------------------------------------------------------------------ composite learning (P1)-(P5)
def _feed(net, f, X_of, steps, seed=0):
    """Plant q'' = f(X) + b (b random), Euler-integrated at DT, X_k = X_of(k); xi = 0, so only the
    composite-learning term teaches. Returns the Q_k of field 0 after each step."""
    rng = np.random.default_rng(seed)
    n = 2
    qd, out, zero = np.zeros(n), np.zeros(n), np.zeros(n)
    Qs = []
    for k in range(steps):
        X = X_of(k)
        b = rng.normal(size=n)
        net.evaluate(X, out)
        net.observe(qd, b)
        net.update(zero, DT)
        Qs.append(net.learning.Q[0].copy())
        qd = qd + DT * (f(X) + b)
    return np.array(Qs)


def _exciting(k):
    t = k * DT
    return 0.6 * np.array([np.sin(3.1 * t), np.cos(2.3 * t), np.sin(5.7 * t + 1), np.cos(1.3 * t)])


A = np.array([[1.5, -2.0], [0.3, 0.7], [-1.1, 0.4], [0.9, 0.2], [-0.5, 1.3]])  # f = A^T [1, X]


def _linear(X):
    return A[0] + X @ A[1:]


def test_composite_learning_identifies_a_linear_f_exactly_with_overlapping_fields():
    """Two overlapping fields: each field's local least squares (P2)-(P3) is exact for a linear f,
    so theta_k is the linear map re-centred at c_k and f_hat = f everywhere they cover."""
    centers = [[0, 0, 0, 0], [0.3, -0.2, 0.1, 0.0]]
    net = _lwnn(learning={"kappa": 200.0, "bandwidth": 50.0, "forgetting": 0.5}, centers=centers, mu=3.0)
    _feed(net, _linear, _exciting, 20000)
    for k, c in enumerate(np.asarray(centers, dtype=float)):
        expect = np.vstack([A[0] + c @ A[1:], A[1:]])
        np.testing.assert_allclose(net.theta[k], expect, atol=1e-6)
    out = np.zeros(2)
    for X in ([0.2, 0.1, -0.3, 0.4], [-0.5, 0.0, 0.2, 0.1]):
        np.testing.assert_allclose(net.evaluate(np.array(X), out), _linear(np.array(X)), atol=1e-6)
    assert net.summary()["ie_fields_excited"] == 2


def test_composite_learning_identifies_a_constant_f_at_a_point():
    """X fixed: Q_k has rank 1 (not interval-excited), yet the prediction at X is learned exactly."""
    net = _lwnn(learning={"kappa": 200.0, "bandwidth": 50.0, "forgetting": 0.5})
    X = np.array([0.2, -0.1, 0.3, 0.0])
    c = np.array([-9.81, 3.5])
    _feed(net, lambda X: c, lambda k: X, 8000)
    np.testing.assert_allclose(net.evaluate(X, np.zeros(2)), c, rtol=1e-8)
    assert net.summary()["ie_fields_excited"] == 0


def test_theta_converges_to_the_least_squares_fit_of_the_stored_pair():
    """A nonlinear f: theta_k tends to Q_k(t_e)^-1 N_k(t_e), the local least-squares fit (P5)."""
    net = _lwnn(learning={"kappa": 200.0, "bandwidth": 50.0, "forgetting": 0.5})

    def f(X):
        return np.array([np.sin(2 * X[0]) + X[1] ** 2, X[2] * X[3] - np.cos(X[1])])

    _feed(net, f, _exciting, 20000)
    L = net.learning
    ls = np.linalg.solve(L.Qs[0], L.Ns[0])
    np.testing.assert_allclose(net.theta[0], ls, atol=1e-6)


def test_interval_excitation_keeps_the_pair_of_the_largest_sigma_min():
    """Excited for 3 s, then X stops: Q_0 loses its excitation under forgetting, the stored pair is
    Q_0 at the step of the largest sigma_min, and Q_0 itself matches an independent accumulation."""
    net = _lwnn(learning={"kappa": 50.0, "bandwidth": 50.0, "forgetting": 2.0})
    X_stop = _exciting(3000)
    Q = _feed(net, _linear, lambda k: _exciting(k) if k < 3000 else X_stop, 6000)
    smins = np.linalg.eigvalsh(Q)[:, 0]
    best = int(np.argmax(smins))
    assert 2000 < best < 3500 and smins[-1] < 0.1 * smins[best]  # (the filters lag X by ~1/lambda_f)
    L = net.learning
    np.testing.assert_allclose(L.Qs[0], Q[best], rtol=1e-12)
    assert L.smin[0] == pytest.approx(smins[best], rel=1e-9)
    # independent accumulation of (P2): filter h, z_f; Q <- g Q + (1 - g) phi_f phi_f^T
    a, g = np.exp(-50.0 * DT), np.exp(-2.0 * DT)
    zf, Qi = np.zeros(5), np.zeros((5, 5))
    for k in range(6000):
        Qi = g * Qi + (1 - g) * np.outer(zf, zf)  # centre 0, wbar = 1: phi_f = [h, z_f]
        X = _exciting(k) if k < 3000 else X_stop
        zf = a * zf + (1 - a) * np.concatenate([[1.0], X])
    np.testing.assert_allclose(Q[-1], Qi, rtol=1e-9, atol=1e-15)


def test_lazy_forgetting_of_an_inactive_field_is_exact():
    """A field left for 1000 steps is decayed by g^1000 when next active, as if every step."""
    centers = [[0, 0, 0, 0], [5, 5, 5, 5]]
    net = _lwnn(learning={"kappa": 50.0, "bandwidth": 50.0, "forgetting": 2.0}, centers=centers, mu=1.0)
    X0, X1 = np.zeros(4), np.full(4, 5.0)
    _feed(net, _linear, lambda k: X0 if (k < 500 or k >= 1500) else X1, 1501)
    L = net.learning
    Q_before = _feed(_lwnn(learning={"kappa": 50.0, "bandwidth": 50.0, "forgetting": 2.0}, centers=centers, mu=1.0),
                     _linear, lambda k: X0, 500)[-1]
    assert L.stamp[0] == 1500
    # field 0's Q at step 1500: its Q after step 499 forgotten for 1001 steps, plus this step's data
    # (1 - g) phi_f phi_f^T, phi_f = [h, z_f] of the filters before this step (centre 0, wbar = 1)
    g, a = np.exp(-2.0 * DT), np.exp(-50.0 * DT)
    zf_prev = (L.zf - (1 - a) * np.concatenate([[1.0], X0])) / a
    np.testing.assert_allclose(L.Q[0], Q_before * g ** 1001 + (1 - g) * np.outer(zf_prev, zf_prev),
                               rtol=1e-9, atol=1e-14)


# ------------------------------------------------------------------ validation
def _build(overrides):
    return runner.build(scenario.resolve(scenario.load("two_link_sine", overrides)))


@pytest.mark.parametrize("table,key", [
    ('leakage={kind="sigma", sigma=0.1, sgima=1.0}', "controller.approximator.leakage.sgima"),
    ('leakage={kind="lambda", sigma=0.1}', "controller.approximator.leakage.kind"),
    ('leakage={kind="e", sigma=0.0}', "controller.approximator.leakage.sigma"),
    ('leakage={kind="e"}', "controller.approximator.leakage.sigma"),
    ("composite_learning={kappa=10.0, bandwidth=50.0}", "controller.approximator.composite_learning.forgetting"),
    ("composite_learning={kappa=10.0, bandwidth=50.0, forgetting=1.0, window=2}",
     "controller.approximator.composite_learning.window"),
    ("composite_learning={kappa=-1.0, bandwidth=50.0, forgetting=1.0}",
     "controller.approximator.composite_learning.kappa"),
    ("composite_learning={kappa=10.0, bandwidth=5000.0, forgetting=1.0}",
     "controller.approximator.composite_learning.bandwidth"),
    ("composite_learning={kappa=10.0, bandwidth=50.0, forgetting=5000.0}",
     "controller.approximator.composite_learning.forgetting"),
    ("composite_learning={kappa=10.0, bandwidth=50.0, forgetting=1.0, ie_level=2.0}",
     "controller.approximator.composite_learning.ie_level"),
    ("composite_learning={kappa=10.0, bandwidth=50.0, forgetting=1.0}, composite={gain=100.0, bandwidth=50.0}",
     "controller.approximator.composite_learning"),
])
def test_bad_tables_name_their_key_in_one_line(table, key):
    with pytest.raises(ScenarioError) as exc:
        _build([f'controller.approximator={{kind="lwnn", {table}}}'])
    assert exc.value.key == key and "\n" not in str(exc.value)


def test_rbf_takes_sigma_or_leakage_not_both():
    with pytest.raises(ScenarioError) as exc:
        _build(['controller.approximator={kind="rbf", grid_points=3, sigma=0.1, leakage={kind="e", sigma=0.1}}'])
    assert exc.value.key == "controller.approximator.leakage"


def test_rbf_has_no_composite_learning():
    with pytest.raises(ScenarioError) as exc:
        _build(['controller.approximator={kind="rbf", grid_points=3, '
                'composite_learning={kappa=10.0, bandwidth=50.0, forgetting=1.0}}'])
    assert exc.value.key == "controller.approximator.composite_learning"


def test_composite_learning_runs_in_the_python_engine_only():
    ov = ["sim.t_end=0.2", "metrics.settle_time=0.1",
          "controller.approximator.composite_learning={kappa=20.0, bandwidth=50.0, forgetting=0.5}"]
    with pytest.raises(ScenarioError, match="sim.engine"):
        runner.run_scenario(scenario.load("two_link_sine", ov + ['sim.engine="compiled"']), None)
    m = runner.run_scenario(scenario.load("two_link_sine", ov), None)[1].metrics
    assert m["engine"] == "python" and m["status"] == "ok" and m["ie_fields_stored"] > 0


# ------------------------------------------------------------------ presets
def test_update_law_presets_tables():
    scn = scenario.load("two_link_sine")
    got = {e.name: e.res.controller.model_dump()["approximator"]
           for e in compare.entries(scn, ["blf_sigma", "blf_emod", "blf_composite_learning"])}
    assert got["blf_sigma"]["leakage"] == {"kind": "sigma", "sigma": presets.LEAK_SIGMA}
    assert got["blf_emod"]["leakage"] == {"kind": "e", "sigma": presets.EMOD_SIGMA}
    assert got["blf_composite_learning"]["composite_learning"] == {
        "kappa": presets.CL_KAPPA, "bandwidth": presets.CL_BANDWIDTH, "forgetting": presets.CL_FORGETTING}
    assert all(a["kind"] == "lwnn" for a in got.values())
