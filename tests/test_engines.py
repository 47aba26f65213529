"""The compiled closed loop computes exactly what the Python loop computes."""

import numpy as np
import pytest

from blf_mujoco import runner, scenario
from blf_mujoco.errors import ScenarioError

CASES = [
    ("paper_one_link_corrected", ["sim.t_end=3"]),
    ("paper_one_link", ["sim.t_end=3", "sim.control_decimation=2", 'controller.approximator={kind="none"}']),
    ("paper_one_link", ["sim.t_end=5", "constraints.tau_d=2.0"]),  # ends in a barrier breach
    ("paper_one_link", ["sim.t_end=3", "controller.e3_init=\"tau_zero\"", "controller.k3=20",
                        'controller.approximator={kind="lwnn", layout="online", mu=0.6, c_theta=10.0}']),
    ("paper_one_link", ["sim.t_end=3", 'reference={kind="setpoint", value=0.4}']),
    # injection: disturbances, sensor noise, quantisation, delay, plant model error, payload events
    ("paper_one_link_corrected", ["sim.t_end=3", 'disturbances=[{kind="white", amplitude=0.3}, '
                                  '{kind="step", amplitude=1.0, t_on=1.0}, {kind="periodic", amplitude=0.5, '
                                  'frequency=2.0}, {kind="impulse", amplitude=3.0, t_on=2.0, duration=0.02}]',
                                  "sensor.q_noise=0.001", "sensor.qd_noise=0.005", "sensor.q_quantum=0.0005",
                                  "sensor.actuation_delay=2"]),
    ("paper_one_link_corrected", ["sim.t_end=3", "plant.mass_scale=1.1", "plant.damping_add=0.3",
                                  "plant.frictionloss=0.2", "plant.payload.mass=0.3", "plant.payload.t_on=1.0",
                                  "plant.payload.t_off=2.0", 'initial.random="feasible"', "scenario.seed=4"]),
]


def _run(root, name, overrides, engine):
    scn = scenario.load(root / "scenarios" / f"{name}.toml", overrides + [f'sim.engine="{engine}"'])
    return runner.run_scenario(scn, None)[1]


@pytest.mark.parametrize("name,overrides", CASES)
def test_engines_agree_bit_for_bit(root, name, overrides):
    py = _run(root, name, overrides, "python")
    cc = _run(root, name, overrides, "compiled")
    assert py.metrics["engine"] == "python" and cc.metrics["engine"] == "compiled"
    assert py.status == cc.status and py.stop_reason == cc.stop_reason
    assert py.series.keys() == cc.series.keys()
    for key in py.series:
        np.testing.assert_array_equal(py.series[key], cc.series[key], err_msg=key)


def test_compiled_engine_refuses_what_it_cannot_run(root, monkeypatch):
    from blf_mujoco import fast

    monkeypatch.setattr(fast, "eligible", lambda setup: "not this one")
    scn = scenario.load(root / "scenarios" / "paper_one_link.toml", ['sim.engine="compiled"', "sim.t_end=0.1",
                                                                     "metrics.settle_time=0.05"])
    with pytest.raises(ScenarioError, match="sim.engine"):
        runner.run_scenario(scn, None)
    scn = scenario.load(root / "scenarios" / "paper_one_link.toml", ["sim.t_end=0.1", "metrics.settle_time=0.05"])
    assert runner.run_scenario(scn, None)[1].metrics["engine"] == "python"  # auto falls back
