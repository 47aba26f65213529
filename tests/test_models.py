"""Model tests: the one-link arm is eq. (44); every registered model steps 1 s with no warning."""

import mujoco
import numpy as np
import pytest

from blf_mujoco import arms
from blf_mujoco.plant import NominalModel, Plant


def test_one_link_dynamics_match_eq44():
    m, l, g, d = 1.0, 1.0, 9.8, 1.0
    model = arms.compile_plant(arms.get_model("one_link").builder(), np.array([1e3]))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(200):
        q, qd, tau = rng.uniform(-3, 3), rng.uniform(-5, 5), rng.uniform(-20, 20)
        data.qpos[0], data.qvel[0], data.ctrl[0] = q, qd, tau
        mujoco.mj_forward(model, data)
        qdd = (tau - d * qd - 0.5 * m * g * l * np.cos(q)) / (m * l**2)  # (44)
        assert abs(data.qacc[0] - qdd) < 1e-9


def test_true_f_is_minus_Minv_bias_with_the_sign_of_44():
    plant = Plant(arms.compile_plant(arms.get_model("one_link").builder(), np.array([10.0])))
    f = np.zeros(1)
    for q, qd in [(0.0, 0.0), (0.3, 0.4), (-0.9, -1.0)]:
        plant.reset(np.array([q]), np.array([qd]))
        plant.true_f(f)
        assert abs(f[0] - (-qd - 4.9 * np.cos(q))) < 1e-12
        np.testing.assert_allclose(plant.mass_matrix(), [[1.0]], atol=1e-12)


def test_ctrlrange_is_tau_d_and_clamps():
    plant = Plant(arms.compile_plant(arms.get_model("one_link").builder(), np.array([3.5])))
    np.testing.assert_allclose(plant.model.actuator_ctrlrange, [[-3.5, 3.5]])
    plant.reset(np.zeros(1), np.zeros(1))
    plant.step(np.array([100.0]))
    assert plant.ctrl[0] == 3.5


def test_nominal_model_mass_scale_scales_M():
    entry = arms.get_model("one_link")
    nom = NominalModel(arms.compile_nominal(entry.builder(), mass_scale=1.3))
    np.testing.assert_allclose(nom.update(np.array([0.4])), [[1.3]], rtol=1e-12)
    out = np.zeros(1)
    np.testing.assert_allclose(nom.solve(np.array([2.6]), out), [2.0], rtol=1e-12)


@pytest.mark.parametrize("name", [m for m in arms.model_names() if m != "file"])  # "file" needs a file
def test_every_model_steps_one_second_without_warning(name):
    spec = arms.get_model(name).builder()
    probe = arms.compile_nominal(arms.get_model(name).builder())
    model = arms.compile_plant(spec, np.full(probe.nu, 10.0))
    plant = Plant(model)
    plant.reset(np.zeros(plant.n), np.zeros(plant.n))
    steps = int(round(1.0 / model.opt.timestep))
    rng = np.random.default_rng(1)
    for _ in range(steps):
        plant.step(rng.uniform(-1, 1, plant.n))
    assert plant.warnings() == {}, plant.warnings()
    assert np.isfinite(plant.q).all() and np.isfinite(plant.qd).all()
