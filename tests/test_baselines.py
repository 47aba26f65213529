"""Baseline controllers (pd, pd_gravity, ctc, ctc_oracle) and the nominal model's G, bias, passive forces."""

import mujoco
import numpy as np
import pytest

from blf_mujoco import arms, controllers, runner, scenario
from blf_mujoco.controllers.base import register_controller
from blf_mujoco.plant import NominalModel, Plant
from blf_mujoco.references import RefSample
from blf_mujoco.schema import StrictModel


def _nominal(name, mass_scale=1.0):
    return NominalModel(arms.compile_nominal(arms.get_model(name).builder(), mass_scale))


def _plant(name, tau_d=1e3):
    n = _nominal(name).n
    return Plant(arms.compile_plant(arms.get_model(name).builder(), np.full(n, tau_d)))


def test_nominal_gravity_is_that_of_eq44():
    nom = _nominal("one_link", mass_scale=1.5)
    g = np.zeros(1)
    for q in (-0.9, 0.0, 0.4):
        nom.gravity(np.array([q]), g)
        assert abs(g[0] - 1.5 * 4.9 * np.cos(q)) < 1e-12


def test_nominal_dynamics_reproduce_the_plants_f_on_the_two_link_arm():
    nom, plant = _nominal("two_link"), _plant("two_link")
    rng = np.random.default_rng(0)
    b, p, f = np.zeros(2), np.zeros(2), np.zeros(2)
    for _ in range(20):
        q, qd = rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2)
        plant.reset(q, qd)
        plant.true_f(f)
        M = nom.dynamics(q, qd, b, p)
        np.testing.assert_allclose(np.linalg.solve(M, p - b), f, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(M, plant.mass_matrix(), rtol=1e-12)
        np.testing.assert_allclose(p, -np.array([0.5, 0.3]) * qd, rtol=1e-12)  # joint damping
        g = np.zeros(2)
        nom.gravity(q, g)
        plant.reset(q, np.zeros(2))
        plant.true_f(f)
        np.testing.assert_allclose(g, -plant.mass_matrix() @ f, rtol=1e-10, atol=1e-12)


def test_gravity_leaves_the_factorisation_of_update_alone():
    nom = _nominal("two_link")
    q1, q2 = np.array([0.3, -0.4]), np.array([1.1, 0.9])
    M1 = nom.update(q1).copy()
    nom.gravity(q2, np.zeros(2))
    y, x = np.array([1.0, -2.0]), np.zeros(2)
    np.testing.assert_allclose(nom.solve(y, x), np.linalg.solve(M1, y), rtol=1e-12)


def _build(table_ctrl, name="paper_one_link_corrected", root=None, overrides=()):
    path = root / "scenarios" / f"{name}.toml"
    scn = scenario.load(path, [f"controller={table_ctrl}", *overrides])
    return runner.build(scenario.resolve(scn))


def _ref(n, yd, yd_dot, yd_ddot):
    r = RefSample(n)
    r.yd[:], r.yd_dot[:], r.yd_ddot[:] = yd, yd_dot, yd_ddot
    return r


def test_pd_laws(root):
    tau = np.zeros(1)
    ref = _ref(1, 0.5, 0.1, 0.0)
    q, qd = np.array([0.2]), np.array([-0.3])
    pd = _build('{kind="pd",kp=30.0,kd=4.0}', root=root).controller
    pd.compute(0.0, q, qd, ref, tau)
    assert np.isclose(tau[0], 30.0 * 0.3 + 4.0 * 0.4)
    assert pd.barriers == {} and set(pd.signals) >= {"e1", "tau_pd"}
    pdg = _build('{kind="pd_gravity",kp=30.0,kd=4.0}', root=root, overrides=["nominal.mass_scale=1.2"]).controller
    pdg.compute(0.0, q, qd, ref, tau)
    assert np.isclose(tau[0], 30.0 * 0.3 + 4.0 * 0.4 + 1.2 * 4.9 * np.cos(0.2))  # the nominal model's G


@pytest.mark.parametrize("kind", ["ctc_oracle", "ctc"])
def test_computed_torque_gives_the_commanded_acceleration_on_the_two_link_arm(root, kind):
    setup = _build(f'{{kind="{kind}",kp=[25.0, 36.0],kd=[10.0, 12.0]}}', name="two_link_sine", root=root)
    c, plant = setup.controller, _plant("two_link")
    rng = np.random.default_rng(1)
    tau = np.zeros(2)
    for _ in range(10):
        q, qd = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        ref = _ref(2, rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2))
        c.compute(0.0, q, qd, ref, tau)
        want = ref.yd_ddot - np.array([10.0, 12.0]) * (qd - ref.yd_dot) - np.array([25.0, 36.0]) * (q - ref.yd)
        plant.data.qpos[:], plant.data.qvel[:], plant.data.ctrl[:] = q, qd, tau
        mujoco.mj_forward(plant.model, plant.data)
        np.testing.assert_allclose(plant.data.qacc, want, rtol=1e-9, atol=1e-9)
    assert c.summary() == {"oracle": kind == "ctc_oracle"}


def test_only_oracles_get_the_plants_model_and_must_say_so(root):
    assert controllers.get_controller("ctc_oracle").oracle
    assert "ORACLE" in controllers.get_controller("ctc_oracle").description
    assert not any(controllers.get_controller(k).oracle for k in controllers.controller_kinds() if k != "ctc_oracle")
    # The oracle model is the plant's: a nominal mass error does not reach it.
    ora = _build('{kind="ctc_oracle",kp=25.0,kd=10.0}', root=root, overrides=["nominal.mass_scale=2.0"]).controller
    nom = _build('{kind="ctc",kp=25.0,kd=10.0}', root=root, overrides=["nominal.mass_scale=2.0"]).controller
    assert ora.model.update(np.zeros(1))[0, 0] == pytest.approx(1.0)
    assert nom.model.update(np.zeros(1))[0, 0] == pytest.approx(2.0)

    class P(StrictModel):
        kind: str = "x"

    with pytest.raises(ValueError, match="oracle"):
        register_controller("sneaky", P, "computed torque with the true model", oracle=True)(lambda p, c: None)
