"""Unit tests of the BLF law (6)-(19): the torque formula, the barrier-invariant e3 update, breaches."""

import numpy as np
import pytest

from blf_mujoco import arms
from blf_mujoco.approximators.zero import Zero
from blf_mujoco.controllers.blf import BLFController
from blf_mujoco.errors import BarrierBreach, ConfigValueError
from blf_mujoco.plant import NominalModel
from blf_mujoco.references import RefSample

GAINS = dict(lambda1=[2.0], lambda2=5.0, lambda3=7.0, k1=[0.5], k2=[0.6], k3=[9.0])


def _controller(dt=0.001, mass_scale=1.0, **kw):
    nominal = NominalModel(arms.compile_nominal(arms.get_model("one_link").builder(), mass_scale))
    gains = {**GAINS, **kw}
    return BLFController(1, dt, nominal, Zero(1), **gains)


def _ref(yd=0.5, yd_dot=0.0, yd_ddot=-0.02):
    r = RefSample(1)
    r.yd[:], r.yd_dot[:], r.yd_ddot[:] = yd, yd_dot, yd_ddot
    return r


def test_torque_is_eq12_13_19():
    c = _controller(mass_scale=1.7)
    ref = _ref(0.5, 0.05, -0.02)
    q, qd = np.array([0.3]), np.array([0.1])
    c.reset(q, qd, ref)
    tau = np.zeros(1)
    c.compute(0.0, q, qd, ref, tau)
    e1 = 0.3 - 0.5
    alpha1 = 0.05 - 2.0 * e1
    e2 = 0.1 - alpha1
    alpha1_dot = -0.02 - 2.0 * (0.1 - 0.05)
    xi = e2 / (0.36 - e2**2)
    s = xi / 2 - alpha1_dot + (0.36 - e2**2) * e1 / (0.25 - e1**2)
    tau_r = 1.7 * (-5.0 * e2 - 0.0 - s)
    assert np.isclose(c.xi[0], xi) and np.isclose(c.tau_r[0], tau_r)
    assert np.isclose(tau[0], tau_r)  # e3(0) = 0
    # The next step applies tau_r + e3 with e3 advanced by (19).
    c.compute(0.001, q, qd, ref, tau)
    assert np.isclose(tau[0], c.tau_r[0] + c.e3[0]) and c.e3[0] != 0.0


def test_e3_never_crosses_its_barrier_even_with_huge_xi():
    k3 = 9.0
    c = _controller(dt=0.01)
    ref = _ref()
    rng = np.random.default_rng(0)
    tau = np.zeros(1)
    q = np.array([0.5])
    c.reset(q, np.array([0.0]), ref)
    naive_crossed = False
    for i in range(2000):
        # e2 within 1e-9 of k2 = 0.6 on either side: |xi| ~ 1e8
        e2 = rng.choice([-1.0, 1.0]) * (0.6 - rng.uniform(1e-12, 1e-9))
        qd = np.array([e2])  # alpha1 = 0 at e1 = 0, y_d' = 0
        e3_before = c.e3_state.copy()
        c.compute(i * 0.01, q, qd, ref, tau)
        assert abs(c.e3_state[0]) < k3
        u = c.xi[0] / 1.0  # M = 1
        naive = e3_before[0] + 0.01 * (-7.0 * e3_before[0] - (k3**2 - e3_before[0] ** 2) * u)
        naive_crossed |= abs(naive) >= k3
    assert naive_crossed  # an Euler step of (19) would have left (-k3, k3)


def test_e3_update_converges_to_the_ode_of_19():
    """With u = M^-1 xi held, the split update matches a fine RK4 solution of (19) to O(dt)."""
    k3, lam3 = 9.0, 7.0

    def rhs(e3, u):
        return -lam3 * e3 - (k3**2 - e3**2) * u

    for dt in (1e-3, 1e-4):
        c = _controller(dt=dt)
        ref = _ref(yd=0.0, yd_dot=0.0, yd_ddot=0.0)
        q, qd = np.array([0.0]), np.array([0.2])  # e1 = 0, e2 = 0.2: xi = 0.625, M = 1
        c.reset(q, qd, ref)
        tau = np.zeros(1)
        T = 0.05
        for i in range(int(round(T / dt))):
            c.compute(i * dt, q, qd, ref, tau)
        e3, u, h = 0.0, 0.2 / (0.36 - 0.04), 1e-6
        for _ in range(int(round(T / h))):
            a = rhs(e3, u)
            b = rhs(e3 + h / 2 * a, u)
            cc = rhs(e3 + h / 2 * b, u)
            d = rhs(e3 + h * cc, u)
            e3 += h / 6 * (a + 2 * b + 2 * cc + d)
        err = abs(c.e3_state[0] - e3)
        assert err < 50 * dt * abs(e3), (dt, err, e3)


def test_breach_of_e1_or_e2_raises():
    c = _controller()
    ref = _ref(yd=0.0, yd_dot=0.0, yd_ddot=0.0)
    tau = np.zeros(1)
    c.reset(np.array([0.0]), np.array([0.0]), ref)
    with pytest.raises(BarrierBreach) as exc:
        c.compute(0.0, np.array([0.5]), np.array([0.0]), ref, tau)  # |e1| = k1
    assert exc.value.signal == "e1"
    with pytest.raises(BarrierBreach) as exc:
        c.compute(0.0, np.array([0.0]), np.array([-0.7]), ref, tau)
    assert exc.value.signal == "e2"
    with pytest.raises(BarrierBreach):
        c.compute(0.0, np.array([np.nan]), np.array([0.0]), ref, tau)


def test_tau_zero_initialisation():
    c = _controller(e3_init="tau_zero")
    ref = _ref(yd=0.3, yd_dot=0.0, yd_ddot=0.0)
    q, qd = np.array([0.3]), np.array([0.0])
    c.reset(q, qd, ref)
    tau = np.zeros(1)
    c.compute(0.0, q, qd, ref, tau)
    assert abs(tau[0]) < 1e-12  # tau(0) = 0, e3(0) = -tau_r(0)
    small = _controller(e3_init="tau_zero", k3=[1e-3])
    with pytest.raises(ConfigValueError, match="e3_init"):
        small.reset(q, np.array([0.5]), ref)


def test_controllers_never_touch_the_plant(root):
    """Controllers and approximators get no Plant and read no ground-truth field of MjData."""
    import dataclasses

    from blf_mujoco.controllers import ControllerContext
    from blf_mujoco.plant import Plant

    assert all(f.type not in ("Plant", Plant) for f in dataclasses.fields(ControllerContext))
    forbidden = ("Plant", "qfrc_bias", "qfrc_passive", "true_f", "mj_step", "mass_matrix(")
    for folder in ("controllers", "approximators"):
        for path in (root / "blf_mujoco" / folder).glob("*.py"):
            text = path.read_text()
            for word in forbidden:
                assert word not in text, f"{path.name} mentions {word}"
