"""One closed loop: the compiled and the Python control phase give the same run, bit for bit, in
every case (n = 1, 2, 7; every injection; a breach; a divergence; a rejected control; a reference
kind the loop has never seen), and today's figures did not change when the loop was rewritten."""

import json
from pathlib import Path

import numpy as np
import pytest

from blf_mujoco import runner, scenario
from blf_mujoco.errors import ScenarioError
from blf_mujoco.references import Reference, reference_kinds, register_reference
from blf_mujoco.schema import PerJoint, StrictModel

_TIMING = {"wall_time_s", "realtime_factor", "engine", "nn_time_share"}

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
    # the largest step disturbance a scenario accepts: the plant diverges at t = 0.5 s
    ("paper_one_link", ["sim.t_end=3", 'disturbances=[{kind="step", amplitude=1e12, t_on=0.5}]']),
    ("two_link_sine", ["sim.t_end=1.5", "metrics.settle_time=0.5"]),  # n = 2, a 3^4 grid LWNN
    ("panda_sine", ["sim.t_end=1.5", "metrics.settle_time=0.5", "sensor.qd_noise=0.001",
                    "sensor.actuation_delay=1"]),  # n = 7, online LWNN
    # anti-windup while a payload saturates the motor
    ("paper_one_link_corrected", ["sim.t_end=3", "plant.payload.mass=0.3", "plant.payload.offset=[1.0, 0.0, 0.0]",
                                  "controller.anti_windup=true"]),
    # composite learning (docs/composite.md): n = 2 grid, and n = 7 online with noise, model error, payload
    ("two_link_sine", ["sim.t_end=1.5", "metrics.settle_time=0.5",
                       "controller.approximator.composite={gain=500.0, bandwidth=50.0}"]),
    ("panda_model_error", ["sim.t_end=1.5", "metrics.settle_time=0.5", "sensor.qd_noise=0.001",
                           "plant.payload.mass=0.5", "plant.payload.t_on=0.5",
                           "controller.approximator.composite={gain=800.0, bandwidth=100.0}"]),
    # leakage of the update (approximators/leakage.py): sigma-modification on the grid, e-modification
    # with composite adaptation and anti-windup on the online 7-DOF LWNN
    ("two_link_sine", ["sim.t_end=1.5", "metrics.settle_time=0.5",
                       'controller.approximator.leakage={kind="sigma", sigma=0.1}']),
    ("panda_sine", ["sim.t_end=1.0", "metrics.settle_time=0.5", "controller.anti_windup=true",
                    'controller.approximator.leakage={kind="e", sigma=1.0}',
                    "controller.approximator.composite={gain=500.0, bandwidth=50.0}"]),
    # the barrier ablations (controllers/blf.py): all three quadratic where the log law breaks down
    # (no breakdown: it leaves the box instead); e2 quadratic beside a log e1 held by the fallback;
    # e3 quadratic on n = 2 (the unbounded linear e3 map), which breaks down on e2
    ("paper_one_link", ["sim.t_end=5", "constraints.tau_d=2.0",
                        'controller.barrier={e1="quadratic", e2="quadratic", e3="quadratic"}']),
    ("paper_one_link", ["sim.t_end=5", "constraints.tau_d=2.0", 'controller.barrier.e2="quadratic"',
                        'sim.on_breakdown="continue"']),
    ("two_link_sine", ["sim.t_end=1.5", "metrics.settle_time=0.5", 'controller.barrier.e3="quadratic"']),
    # a run longer than one block of the loop (4096 steps), recorded every 7th step
    ("paper_one_link_corrected", ["sim.t_end=9.5", "output.record_every=7"]),
]


def _run(name, overrides, engine):
    scn = scenario.load(name, overrides + [f'sim.engine="{engine}"'])
    return runner.run_scenario(scn, None)[1]


def assert_same_run(a, b):
    assert a.status == b.status and a.stop_reason == b.stop_reason
    assert a.series.keys() == b.series.keys()
    for key in a.series:
        np.testing.assert_array_equal(a.series[key], b.series[key], err_msg=key)
    ma = {k: v for k, v in a.metrics.items() if k not in _TIMING}
    mb = {k: v for k, v in b.metrics.items() if k not in _TIMING}
    np.testing.assert_equal(ma, mb)  # NaN == NaN here


@pytest.mark.parametrize("name,overrides", CASES)
def test_engines_agree_bit_for_bit(name, overrides):
    py = _run(name, overrides, "python")
    cc = _run(name, overrides, "compiled")
    assert py.metrics["engine"] == "python" and cc.metrics["engine"] == "compiled"
    assert_same_run(py, cc)


def test_the_cases_cover_a_breach_a_divergence_and_long_runs():
    statuses = {_run(name, ov, "compiled").status for name, ov in CASES}
    assert statuses == {"ok", "breakdown", "diverged", "violated"}


def test_a_divergence_keeps_every_finite_row_and_stops_at_once():
    r = _run("paper_one_link", ["sim.t_end=3", 'disturbances=[{kind="step", amplitude=1e12, t_on=0.5}]'],
             "compiled")
    assert r.status == "diverged" and "diverged" in r.stop_reason
    assert r.metrics["steps"] == 501 and len(r.series["t"]) == 501  # rows 0 .. 500 (t = 0.5 s)
    assert np.isfinite(r.series["q"]).all() and abs(r.series["q"][-1, 0]) < 1  # the state before the push
    assert r.metrics["min_margin"]["q"][0] > 0 and np.isfinite(r.metrics["rms_e1"][0])
    assert runner.EXIT_CODES[r.status] == 4


def test_a_rejected_control_is_recorded_as_applied_and_ends_the_run():
    # PD with a huge gain: |tau| > 1e10 N m, which MuJoCo discards (mjWARN_BADCTRL) and applies as 0.
    scn = scenario.load("paper_one_link", ["sim.t_end=1", "constraints.tau_d=1e12", "metrics.settle_time=0.5",
                                           'controller={kind="pd", kp=1e12}'])
    r = runner.run_scenario(scn, None)[1]
    assert r.status == "rejected" and "rejected" in r.stop_reason and runner.EXIT_CODES["rejected"] == 5
    assert r.metrics["steps"] == 1 and r.metrics["mujoco_warnings"] == {"mjWARN_BADCTRL": 1}
    assert r.series["tau_cmd"][0, 0] == pytest.approx(3e11) and r.series["tau"][0, 0] == 0.0  # applied: none


# ------------------------------------------------------------------ a reference kind the loop never saw
class _ChirpCfg(StrictModel):
    kind: str = "test_chirp"
    amplitude: PerJoint  # rad
    rate: float  # rad/s^2: y_d = A sin(rate t^2 / 2)


class _Chirp(Reference):
    """A test-only kind in plain numpy: y_d = A sin(r t^2 / 2)."""

    def __init__(self, amplitude, rate):
        self.a, self.r = np.asarray(amplitude, float), float(rate)
        self.n = len(self.a)

    def fill(self, k0, dt, yd, yd_dot, yd_ddot):
        type(self).blocks += 1
        t = ((k0 + np.arange(len(yd))) * dt)[:, None]
        ph = 0.5 * self.r * t**2
        yd[:] = self.a * np.sin(ph)
        yd_dot[:] = self.a * np.cos(ph) * self.r * t
        yd_ddot[:] = self.a * (np.cos(ph) * self.r - np.sin(ph) * (self.r * t) ** 2)

    def sample(self, t, out):
        ph = 0.5 * self.r * t**2
        out.yd[:] = self.a * np.sin(ph)
        out.yd_dot[:] = self.a * np.cos(ph) * self.r * t
        out.yd_ddot[:] = self.a * (np.cos(ph) * self.r - np.sin(ph) * (self.r * t) ** 2)
        return out

    def bounds(self):
        return np.abs(self.a), np.full(self.n, np.inf)

    blocks = 0


if "test_chirp" not in reference_kinds():
    register_reference("test_chirp", _ChirpCfg, "test only: a linear chirp")(
        lambda p, ctx: _Chirp(p.amplitude, p.rate))


def test_a_reference_kind_registered_outside_the_loop_runs_compiled():
    ov = ["sim.t_end=9", 'reference={kind="test_chirp", amplitude=0.3, rate=0.05}', "initial.q=0.0",
          "initial.qd=0.0"]
    before = _Chirp.blocks
    cc = _run("paper_one_link_corrected", ov, "compiled")
    assert cc.metrics["engine"] == "compiled" and cc.status == "ok"
    assert _Chirp.blocks - before >= 3  # 9000 steps: filled block by block (4096 a block)
    t = cc.series["t"]
    np.testing.assert_allclose(cc.series["yd"][:, 0], 0.3 * np.sin(0.025 * t**2))
    assert_same_run(cc, _run("paper_one_link_corrected", ov, "python"))


# ------------------------------------------------------------------ today's figures
_BASELINE = Path(__file__).parent / "data" / "metrics_before_one_loop.json"


@pytest.mark.parametrize("name", sorted(json.loads(_BASELINE.read_text())))
def test_the_shipped_scenarios_keep_the_figures_of_the_loop_they_replaced(name):
    """Every metric of every shipped scenario (full horizon) equals the one the earlier loops
    gave (recorded in tests/data before the rewrite), to rounding of the online sums."""
    before = json.loads(_BASELINE.read_text())[name]
    from blf_mujoco import metrics

    now = metrics.jsonable(runner.run_scenario(scenario.load(name), None)[1].metrics)
    _assert_close(now, _renamed(before), name)


def _renamed(before: dict) -> dict:
    """The baseline in today's keys (the figures themselves unchanged): the failure kinds apart
    (docs/outputs.md): commands beyond tau_d are saturation_steps, the BLF's barriers
    barrier_violations / barrier_min_margin, and the status is named after what happened."""
    b = dict(before)
    v, mm = dict(b["violations"]), dict(b["min_margin"])
    b["saturation_steps"] = v.pop("tau")
    b["barrier_violations"] = {k: v.pop(k) for k in ("e1", "e2", "e3")}
    b["barrier_min_margin"] = {k: mm.pop(k) for k in ("e1", "e2", "e3")}
    na = dict(b["near_active_steps"])
    b["barrier_near_active_steps"] = {k: na.pop(k) for k in ("e1", "e2", "e3")}
    b["violations"], b["min_margin"], b["near_active_steps"] = v, mm, na
    if b["status"] == "breached":  # stopped at a barrier (a breakdown), left the box, or only saturated
        b["status"] = ("breakdown" if b["stop_reason"] else "violated" if any(sum(x) for x in v.values())
                       else "ok")
    return b


def _assert_close(now, before, key):
    if isinstance(before, dict):
        assert isinstance(now, dict) and set(before) <= set(now), key
        for k in before:
            _assert_close(now[k], before[k], f"{key}.{k}")
    elif isinstance(before, (int, str, bool)) or before is None:
        assert now == before, key
    else:  # a float or a list of them (None where NaN)
        as_float = lambda v: np.array(v, dtype=float) if v is not None else np.nan  # noqa: E731
        a = np.array([as_float(x) for x in now] if isinstance(now, list) else as_float(now), dtype=float)
        b = np.array([as_float(x) for x in before] if isinstance(before, list) else as_float(before), dtype=float)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=key)


def test_recording_every_nth_row_keeps_the_metrics_and_the_last_row(tmp_path):
    base = ["sim.t_end=5", "constraints.tau_d=2.0"]  # breaches at t = 0.075 s
    for ov in (["sim.t_end=6"], base):
        full = _run("paper_one_link", ov, "compiled")
        thin = _run("paper_one_link", ov + ["output.record_every=10"], "compiled")
        assert thin.metrics["rows_recorded"] == len(thin.series["t"]) < len(full.series["t"])
        np.testing.assert_array_equal(thin.series["t"][:-1], full.series["t"][:-1:10][: len(thin.series["t"]) - 1])
        assert thin.series["t"][-1] == full.series["t"][-1]  # the breach / last row is always kept
        ma = {k: v for k, v in full.metrics.items() if k not in _TIMING | {"rows_recorded", "record_every"}}
        mb = {k: v for k, v in thin.metrics.items() if k not in _TIMING | {"rows_recorded", "record_every"}}
        np.testing.assert_equal(ma, mb)  # metrics over every step, whatever is recorded


def test_streaming_to_disk_gives_the_series_held_in_memory(tmp_path):
    ov = ["sim.t_end=10", "output.plots=false"]
    mem = runner.run_scenario(scenario.load("paper_one_link_corrected", ov), None)[1]
    disk = runner.run_scenario(scenario.load("paper_one_link_corrected", ov), tmp_path / "run")[1]
    stored = np.load(tmp_path / "run" / "timeseries.npz")
    assert set(stored.files) == set(mem.series) | {"joint_names"}
    for key in mem.series:
        np.testing.assert_array_equal(stored[key], mem.series[key], err_msg=key)
        np.testing.assert_array_equal(disk.series[key], mem.series[key], err_msg=key)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [".blf-mujoco.json", "metrics.json", "scenario.toml",
                                                                     "timeseries.npz"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging folder left behind


def test_compiled_engine_refuses_what_it_cannot_run():
    # The RBF network has no compiled form: "compiled" is an error, "auto" falls back to Python.
    ov = ["sim.t_end=0.1", "metrics.settle_time=0.05", 'controller.approximator={kind="rbf", grid_points=3}']
    with pytest.raises(ScenarioError, match="sim.engine"):
        runner.run_scenario(scenario.load("paper_one_link", ov + ['sim.engine="compiled"']), None)
    assert runner.run_scenario(scenario.load("paper_one_link", ov), None)[1].metrics["engine"] == "python"


# ------------------------------------------------------------------ signals the recorder cannot lose
def test_a_controller_that_rebinds_a_recorded_signal_fails_loudly():
    from blf_mujoco.controllers.pd import PDController

    c = PDController(1, [1.0], [0.1])
    c.e1[:] = 1.0  # writing into it is the contract
    with pytest.raises(AttributeError, match="recorded signal"):
        c.e1 = np.zeros(1)
    c.unrelated = np.zeros(3)  # other attributes are free
    c.unrelated = np.ones(3)


def test_signals_are_read_through_the_interface_at_every_step():
    """A controller whose signals mapping hands out fresh values each step records them."""
    from blf_mujoco import loop
    from blf_mujoco.controllers.base import Controller

    class Counting(Controller):
        def __init__(self):
            self.n = 1
            self._k = np.zeros(1)
            self.signals = {"k": self._k}
            self.barriers = {}

        def reset(self, q, qd, ref):
            pass

        def compute(self, t, q, qd, ref, tau):
            self._k += 1.0
            tau[:] = 0.0

    res = scenario.resolve(scenario.load("paper_one_link", ["sim.t_end=0.02", "metrics.settle_time=0.01"]))
    setup = runner.build(res)
    setup.controller = Counting()
    r = runner.simulate(setup)
    np.testing.assert_array_equal(r.series["k"][:, 0], np.arange(1, 21))
    assert loop.LOOP_SIGNALS[0] == "q"


def test_anti_windup_keeps_f_hat_bounded_while_the_motor_saturates():
    """A 0.3 kg payload at the tip of the one-link arm: the command is clamped on almost every step;
    the paper's update winds f_hat up to about -18.6 rad/s^2 against a true f of at least -4.9."""
    ov = ["plant.payload.mass=0.3", "plant.payload.offset=[1.0, 0.0, 0.0]"]
    plain = _run("paper_one_link_corrected", ov, "compiled")
    guarded = _run("paper_one_link_corrected", ov + ["controller.anti_windup=true"], "compiled")
    f_min = plain.series["f"].min()
    assert plain.metrics["saturated_fraction"][0] > 0.9
    assert np.nanmin(plain.series["f_hat"]) < 3 * f_min  # wound up
    assert np.nanmin(guarded.series["f_hat"]) > f_min  # bounded by what f does
