"""Injection: disturbances, sensor model, delay, plant model error, payload, random initial states."""

import numpy as np
import pytest

from blf_mujoco import runner, scenario
from blf_mujoco.errors import ScenarioError
from blf_mujoco.injection import ImpulseDist, PeriodicDist, StepDist, WhiteDist, disturbance_series


def _setup(root, overrides, name="paper_one_link_corrected"):
    scn = scenario.load(root / "scenarios" / f"{name}.toml", ["metrics.settle_time=0.2"] + list(overrides))
    return runner.build(scenario.resolve(scn))


def _run(root, overrides, name="paper_one_link_corrected"):
    scn = scenario.load(root / "scenarios" / f"{name}.toml", ["metrics.settle_time=0.2"] + list(overrides))
    return runner.run_scenario(scn, None)[1]


def test_disturbance_kinds_and_masks():
    rng = np.random.default_rng(0)
    dt, K = 0.01, 300
    d = disturbance_series([StepDist(kind="step", amplitude=[1.0, 2.0], t_on=1.0, t_off=2.0)], 2, dt, K, rng)
    assert d[:100].sum() == 0 and np.allclose(d[100:200], [1.0, 2.0]) and d[200:].sum() == 0
    d = disturbance_series([ImpulseDist(kind="impulse", amplitude=[5.0], t_on=0.5, duration=0.03)], 1, dt, K, rng)
    assert np.count_nonzero(d) == 3 and d.max() == 5.0
    d = disturbance_series([PeriodicDist(kind="periodic", amplitude=[2.0], frequency=1.0)], 1, dt, K, rng)
    assert np.isclose(d[25, 0], 2.0) and np.isclose(d[:100].mean(), 0.0, atol=1e-9)
    d = disturbance_series([WhiteDist(kind="white", amplitude=[0.0, 3.0], joints=[1])], 2, dt, 20000, rng)
    assert (d[:, 0] == 0).all() and abs(d[:, 1].std() - 3.0) < 0.1
    d = disturbance_series([WhiteDist(kind="white", amplitude=[1.0], bandwidth=5.0)], 1, dt, K, rng)
    assert (d[0:10] == d[0]).all() and d[10, 0] != d[9, 0]  # held for 1 / (2 * 5 Hz) = 10 steps


def test_disturbance_reaches_the_plant_and_is_not_part_of_f(root):
    quiet = _run(root, ["sim.t_end=2"])
    pushed = _run(root, ["sim.t_end=2", 'disturbances=[{kind="step", amplitude=3.0, t_on=1.0}]'])
    s0, s1 = quiet.series, pushed.series
    before = s0["t"] < 1.0
    np.testing.assert_array_equal(s0["q"][before], s1["q"][before])
    assert np.abs(s1["q"][~before] - s0["q"][~before]).max() > 1e-4
    assert np.allclose(s1["disturbance"][s1["t"] >= 1.0], 3.0)
    # f is the plant's own dynamics at the visited state, with or without the push
    assert np.allclose(s1["f"], -s1["qd"] - 4.9 * np.cos(s1["q"]), atol=1e-9)


def test_sensor_noise_and_quantisation_are_what_the_controller_sees(root):
    r = _run(root, ["sim.t_end=1", "sensor.q_noise=0.002", "sensor.q_quantum=0.001"])
    s = r.series
    assert np.allclose(s["q_meas"] / 0.001, np.round(s["q_meas"] / 0.001))
    err = s["q_meas"] - s["q"]
    assert 0.0015 < err.std() < 0.0025
    np.testing.assert_allclose(s["e1"], s["q_meas"] - s["yd"], atol=1e-12)  # the controller's e1


def test_actuation_delay_shifts_the_applied_torque(root):
    r = _run(root, ["sim.t_end=0.5", "sensor.actuation_delay=3"])
    s = r.series
    assert (s["tau_applied"][:3] == 0).all()
    np.testing.assert_array_equal(s["tau_applied"][3:], s["tau_cmd"][:-3])


def test_plant_model_error_leaves_the_nominal_model_alone(root):
    setup = _setup(root, ["plant.mass_scale=1.5", "plant.damping_add=0.7", "plant.frictionloss=0.2"])
    assert np.isclose(setup.plant.model.body_mass[1], 1.5)
    assert np.isclose(setup.nominal.model.body_mass[1], 1.0)
    assert np.isclose(setup.plant.model.dof_damping[0], 1.7)
    assert np.isclose(setup.plant.model.dof_frictionloss[0], 0.2)


def test_payload_picked_up_and_dropped_mid_run(root):
    r = _run(root, ["sim.t_end=3", "plant.payload.mass=0.5", "plant.payload.offset=[1.0, 0.0, 0.0]",
                    "plant.payload.t_on=1.0", "plant.payload.t_off=2.0"])
    s = r.series
    # f = M^-1 (passive - bias) of the plant: the payload changes it while it is carried
    base = -s["qd"] - 4.9 * np.cos(s["q"])
    # the change at period k takes effect from the state of period k + 1 (the next mj_step1)
    on = (s["t"] > 1.0005) & (s["t"] < 2.0005)
    assert np.allclose(s["f"][~on], base[~on], atol=1e-9)
    assert np.abs(s["f"][on] - base[on]).mean() > 0.1


def test_random_initial_states_are_inside_D_and_seeded(root):
    a = _setup(root, ['initial.random="feasible"', "scenario.seed=3"])
    b = _setup(root, ['initial.random="feasible"', "scenario.seed=3"])
    c = _setup(root, ['initial.random="feasible"', "scenario.seed=4"])
    np.testing.assert_array_equal(a.q0, b.q0)
    assert not np.array_equal(a.q0, c.q0)
    for s in (a, c):
        assert abs(s.q0[0]) <= 1.0 and abs(s.qd0[0]) <= 1.0
    # Adding a disturbance does not change what the same seed draws for the initial state.
    d = _setup(root, ['initial.random="feasible"', "scenario.seed=3",
                      'disturbances=[{kind="white", amplitude=1.0}]'])
    np.testing.assert_array_equal(a.q0, d.q0)


def test_random_box_reports_initial_errors_outside_the_barriers(root):
    with pytest.raises(ScenarioError, match="barrier"):
        for seed in range(50):  # some draw in the box lands outside the e1/e2 barriers
            _setup(root, ['initial.random="box"', f"scenario.seed={seed}"])


def test_injection_validation(root):
    with pytest.raises(ScenarioError, match="disturbances"):
        _setup(root, ['disturbances=[{kind="step", amplitude=1.0, joints=[3]}]'])
    with pytest.raises(ScenarioError, match="kind"):
        _setup(root, ['disturbances=[{kind="brownian", amplitude=1.0}]'])
    with pytest.raises(ScenarioError, match="unknown key"):
        _setup(root, ["sensor.q_nosie=0.1"])
    with pytest.raises(ScenarioError, match="plant.random.mass_scale"):
        _setup(root, ["plant.random.mass_scale=[1.2, 0.8]"])
