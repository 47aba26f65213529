"""Gaussian RBF network (approximators/rbf.py): values, the update law, projection, its bound, the loop."""

import numpy as np
import pytest

from blf_mujoco import runner, scenario
from blf_mujoco.approximators import approximator_kinds
from blf_mujoco.approximators.layouts import grid_centers
from blf_mujoco.approximators.rbf import GaussianRBF
from blf_mujoco.errors import ScenarioError


def test_gaussian_values_with_normalised_input():
    c = np.array([[0.0, 0.0], [1.0, -1.0]])
    net = GaussianRBF(c, n_out=1, width=0.8, gamma=1.0, offset=np.array([0.5, 0.0]), scale=np.array([2.0, 4.0]))
    X = np.array([0.5 + 2 * 0.3, 4 * -0.2])  # normalised x = (0.3, -0.2)
    S = net.features(X)
    want = np.exp(-np.array([0.09 + 0.04, 0.49 + 0.64]) / 0.64)
    np.testing.assert_allclose(S, want, rtol=1e-13)
    net.W[:] = [[2.0], [-3.0]]
    out = np.zeros(1)
    assert net.evaluate(X, out)[0] == pytest.approx(2 * want[0] - 3 * want[1])


def test_update_is_the_lyapunov_law_with_sigma_modification():
    net = GaussianRBF(grid_centers(2, 3), n_out=2, width=1.0, gamma=7.0, sigma=0.3)
    rng = np.random.default_rng(0)
    net.W[:] = rng.normal(size=net.W.shape)
    W0 = net.W.copy()
    X = np.array([0.2, -0.7])
    S = net.features(X)
    xi, dt = np.array([0.5, -1.5]), 0.01
    net.update(xi, dt)
    np.testing.assert_allclose(net.W, W0 + dt * 7.0 * (np.outer(S, xi) - 0.3 * W0), rtol=1e-13, atol=1e-15)


def test_projection_bounds_every_weight_and_the_output():
    net = GaussianRBF(grid_centers(2, 4), n_out=1, width=0.7, gamma=1e4, c_w=0.5)
    rng = np.random.default_rng(1)
    out = np.zeros(1)
    for _ in range(300):
        X = rng.uniform(-1, 1, 2)
        net.evaluate(X, out)
        assert abs(out[0]) <= net.output_bound(X)[0] + 1e-12
        net.update(rng.choice([-1.0, 1.0]) * np.array([1e3]), 0.01)
        assert np.abs(net.W).max() <= 0.5
    assert np.isclose(np.abs(net.W).max(), 0.5)
    net.W[:] = 0.5  # the bound is reached with every weight at +c_w
    X = np.array([0.1, 0.2])
    assert net.evaluate(X, out)[0] == pytest.approx(net.output_bound(X)[0])
    assert GaussianRBF(grid_centers(2, 2), 1, 1.0, 1.0).output_bound(X) is None  # no projection: no bound


def test_registered_with_grid_and_explicit_layouts(root):
    assert "rbf" in approximator_kinds()
    path = root / "scenarios" / "two_link_sine.toml"
    setup = runner.build(scenario.resolve(scenario.load(path, ['controller.approximator={kind="rbf",grid_points=3}'])))
    net = setup.controller.approximator
    assert net.n_neurons == 81 and net.width == pytest.approx(1.0)  # spacing of a 3-point grid on [-1, 1]
    np.testing.assert_allclose(net.scale, [1.2, 1.2, 2.0, 2.0])
    for table, key in (('{kind="rbf",layout="explicit",centers=[[0.0,0.0]]}', "controller.approximator.width"),
                       ('{kind="rbf",layout="explicit",width=1.0,centers=[[0.0,0.0,0.0]]}',
                        "controller.approximator.centers")):
        with pytest.raises(ScenarioError) as exc:
            runner.build(scenario.resolve(scenario.load(root / "scenarios" / "paper_one_link.toml",
                                                        [f"controller.approximator={table}"])))
        assert exc.value.key == key


def test_blf_with_rbf_learns_f_in_closed_loop(root):
    scn = scenario.load(root / "scenarios" / "paper_one_link_corrected.toml",
                        ["sim.t_end=10", 'controller.approximator={kind="rbf",grid_points=3,gamma=100.0,c_w=10.0}'])
    _, r = runner.run_scenario(scn, None)
    s = r.series
    err = np.abs(s["f"] - s["f_hat"])[:, 0]
    assert err[s["t"] > 6].mean() < 0.05 * err[s["t"] < 0.5].mean()
    assert r.metrics["neurons"] == 9 and r.metrics["rms_e1_settled"][0] < 0.005


def test_online_rbf_allocates_where_the_state_goes_and_is_continuous():
    net = GaussianRBF(np.zeros((0, 2)), 1, width=0.3, gamma=10.0, capacity=4, s_gen=0.1, n_in=2)
    out = np.zeros(1)
    net.evaluate(np.array([0.0, 0.0]), out)
    assert net.n_neurons == 1 and out[0] == 0.0
    net.update(np.array([1.0]), 0.1)
    before = net.evaluate(np.array([0.2, 0.0]), np.zeros(1)).copy()  # S = exp(-0.44) > s_gen
    assert net.n_neurons == 1
    after = net.evaluate(np.array([0.6, 0.0]), np.zeros(1))  # S = exp(-4) < s_gen: a new neuron
    assert net.n_neurons == 2 and before[0] > 0
    W = net.W.copy()
    assert W[1, 0] == 0.0  # the new neuron starts at 0: f_hat is unchanged by the allocation
    assert np.isclose(after[0], W[0, 0] * np.exp(-0.36 / 0.09))
    for x in np.linspace(-3, 3, 30):
        net.evaluate(np.array([x, x]), out)
    assert net.n_neurons == 4  # capacity


def test_the_memory_estimate_covers_the_network_and_the_output_bound_is_chunked(monkeypatch):
    from blf_mujoco import resources
    from blf_mujoco.approximators import get_approximator, rbf
    from blf_mujoco.approximators.registry import ApproximatorContext
    from blf_mujoco.errors import ConfigValueError

    n, d, C = 2, 4, 300
    net = GaussianRBF(np.zeros((0, d)), n, 0.5, 10.0, c_w=2.0, capacity=C, s_gen=0.1, n_in=d)
    arrays = sum(v.nbytes for v in vars(net).values() if isinstance(v, np.ndarray))
    assert arrays + 3 * net.W_buf.nbytes <= rbf.rbf_bytes(C, d, n) + 1024  # with 2 copies and the outer product of W
    entry = get_approximator("rbf")
    ctx = ApproximatorContext(n, np.zeros(d), np.ones(d), np.random.default_rng(0), 0.001)
    with pytest.raises(ConfigValueError) as exc:
        entry.build(entry.params(kind="rbf", layout="online", capacity=10**12, width=0.4), ctx)
    assert exc.value.key == "controller.approximator.capacity" and "estimated" in exc.value.message
    monkeypatch.setattr(resources, "memory_limit", lambda: 1000)
    with pytest.raises(ConfigValueError) as exc:
        entry.build(entry.params(kind="rbf", grid_points=3), ctx)  # 81 neurons
    assert exc.value.key == "controller.approximator.grid_points"
    monkeypatch.undo()
    # output_bound in chunks of rows equals the whole (S, N, 2n) computation.
    grid = GaussianRBF(grid_centers(d, 3), n, 0.5, 10.0, c_w=2.0)
    X = np.random.default_rng(1).uniform(-1, 1, size=(37, 5, d))
    whole = grid.output_bound(X)
    monkeypatch.setattr(rbf, "OUTPUT_BOUND_CHUNK", 81 * d * 3)  # 3 rows a chunk
    np.testing.assert_allclose(grid.output_bound(X), whole, rtol=1e-14)
    x = X[..., None, :] - grid.centers
    np.testing.assert_allclose(whole[..., 0], 2.0 * np.exp(-np.sum(x**2, axis=-1) / 0.25).sum(axis=-1), rtol=1e-12)
