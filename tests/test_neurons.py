"""The neuron-count experiment's machinery: its regressors are the networks' own, its fits are exact
where they must be."""

import numpy as np
import pytest

from blf_mujoco.approximators.layouts import grid_centers
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.approximators.rbf import GaussianRBF
from blf_mujoco.experiments import neurons


def test_lwnn_regressors_reproduce_the_networks_output():
    rng = np.random.default_rng(0)
    c = grid_centers(2, 3)
    d, n_out, mu = 2, 2, 1.1
    nn = LocallyWeightedNN(c, n_out=n_out, mu=mu, eta=1.0, c_theta=100.0)
    theta = rng.normal(size=(len(c), d + 1, n_out))
    nn.theta[...] = theta
    x = rng.uniform(-1, 1, size=(50, d))
    F = neurons.lwnn_features(x, c, mu)
    # columns: [wbar_k]_k, then [wbar_k (x_i - c_k,i)]_k for each i
    flat = np.concatenate([theta[:, j, :] for j in range(d + 1)], axis=0)
    out = np.zeros(n_out)
    for r in range(len(x)):
        np.testing.assert_allclose(F[r] @ flat, nn.evaluate(x[r], out), rtol=1e-10, atol=1e-12)


def test_rbf_regressors_are_the_networks_features():
    c = grid_centers(4, 2)
    net = GaussianRBF(c, n_out=1, width=0.9, gamma=1.0)
    x = np.random.default_rng(1).uniform(-1, 1, size=(20, 4))
    F = neurons.rbf_features(x, c, 0.9)
    for r in range(len(x)):
        np.testing.assert_allclose(F[r], net.features(x[r]), rtol=1e-12)


def test_a_linear_f_is_fitted_exactly_by_local_linear_models_but_not_by_gaussians():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, size=(500, 2))
    f = (x @ np.array([[1.5, -0.5], [2.0, 0.3]])) + np.array([0.7, -1.0])
    c = grid_centers(2, 2)
    th = neurons.fit(neurons.lwnn_features(x, c, 4.0), f, [1e-12])[0]
    assert neurons.nrmse(f, neurons.lwnn_features(x, c, 4.0) @ th).max() < 1e-6
    w = neurons.fit(neurons.rbf_features(x, c, 1.0), f, [1e-12])[0]
    assert neurons.nrmse(f, neurons.rbf_features(x, c, 1.0) @ w).max() > 1e-3


def test_needed_counts():
    rows = [{"net": "lwnn", "neurons": 4, "params": 12, "nrmse": [0.2]},
            {"net": "lwnn", "neurons": 9, "params": 27, "nrmse": [0.04, 0.03]},
            {"net": "rbf", "neurons": 9, "params": 9, "nrmse": [0.5]}]
    assert neurons.needed(rows, "lwnn", 0.05) == 9 and neurons.needed(rows, "lwnn", 0.05, "params") == 27
    assert neurons.needed(rows, "rbf", 0.05) is None


@pytest.mark.slow
def test_quick_run_writes_the_page(tmp_path):
    page = neurons.main(tmp_path, quick=True)
    text = page.read_text()
    assert "Quick run" in text and "## Reading" in text
    assert (tmp_path / "figures" / "neurons" / "capacity.png").is_file()
