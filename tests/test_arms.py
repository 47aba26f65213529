"""Arms from 2 to 7 DOF: the robot models, the serial arm, online allocation, and closed loops."""

import mujoco
import numpy as np
import pytest

from blf_mujoco import arms, runner, scenario
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.plant import Plant


@pytest.mark.parametrize("name,n", [("panda", 7), ("xarm7", 7), ("ur5", 6)])
def test_robot_models_have_exactly_the_arm(name, n):
    model = arms.compile_plant(arms.get_model(name).builder(), np.arange(1.0, n + 1))
    assert model.nq == model.nv == model.nu == n
    assert model.neq == 0  # the fingers' mimic equality went with the fingers
    assert [model.joint(i).name for i in range(n)] == list(arms.shipped_arms()[name].joints)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], np.arange(1.0, n + 1))
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert (model.dof_frictionloss == 0).all()
    assert model.nmesh > 0 and model.camera("side") is not None and model.nkey == 1
    assert "finger" not in " ".join(model.body(i).name for i in range(model.nbody))


def test_inertia_report_flags_the_ur5_wrists():
    report = arms.inertia_report(arms.compile_nominal(arms.get_model("ur5").builder()))
    flagged = {r["body"] for r in report if r["issues"]}
    assert {"wrist_1_link", "wrist_2_link", "wrist_3_link"} <= flagged
    assert "upper_arm_link" not in flagged


def test_inertia_report_passes_a_uniform_rod():
    report = arms.inertia_report(arms.compile_nominal(arms.get_model("two_link").builder()))
    assert report and not any(r["issues"] for r in report)


def test_the_shipped_arms_are_rows_over_the_importer():
    """Panda, xArm7 and UR5 are data (arms.erd.SHIPPED) loaded by the importer: its report says
    what it did, the Panda's fingers are dropped (not welded), and the home keyframe is q = 0."""
    assert list(arms.shipped_arms()) == ["panda", "xarm7", "ur5"]
    spec, lim, report = arms.shipped_arms()["panda"].load()
    text = "\n".join(report)
    assert "dropped 2 link(s) with their 2 joint(s): panda_leftfinger, panda_rightfinger" in text
    assert "home keyframe: q = 0, 0, 0, 0, 0, 0, 0 (given)" in text
    model = spec.compile()
    assert model.key("home").qpos.tolist() == [0.0] * 7 and model.njnt == 7
    assert not {"panda_leftfinger", "panda_rightfinger"} & {model.body(i).name for i in range(model.nbody)}
    np.testing.assert_allclose(lim.tau_max, [87, 87, 87, 87, 12, 12, 12])
    assert [model.actuator(i).name for i in range(7)] == [f"panda_joint{i}_motor" for i in range(1, 8)]


def _counting(monkeypatch, module, name, counts):
    real = getattr(module, name)

    def wrapped(*args, **kwargs):
        counts[name] = counts.get(name, 0) + 1
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapped)


def test_one_run_compiles_the_model_once_per_role_and_reads_the_limits_once(monkeypatch):
    """Phase 2's probe is the nominal model (mass scale 1), the oracle a copy of the plant: one
    import of the URDF, one nominal and one plant compilation per run; a second run of the same
    model compiles its plant only."""
    from blf_mujoco.arms import compile as arms_compile
    from blf_mujoco.arms import importer

    arms.clear_caches()
    counts = {}
    _counting(monkeypatch, importer, "_load_arm", counts)
    _counting(monkeypatch, arms_compile, "compile_nominal", counts)
    _counting(monkeypatch, arms, "compile_plant", counts)
    over = ["sim.t_end=0.01", 'controller={kind="ctc_oracle", kp=100.0, kd=20.0}']
    res, r = runner.run_scenario(scenario.load("ur5_sine", over), None)
    assert r.status == "ok" and counts == {"_load_arm": 1, "compile_nominal": 1, "compile_plant": 1}
    runner.run_scenario(scenario.load("ur5_sine", over + ["nominal.mass_scale=1.2"]), None)
    assert counts == {"_load_arm": 1, "compile_nominal": 2, "compile_plant": 2}  # the scaled nominal: new
    runner.run_scenario(scenario.load("ur5_sine", over), None)
    assert counts == {"_load_arm": 1, "compile_nominal": 2, "compile_plant": 3}
    a, b = arms.nominal_model("ur5"), arms.nominal_model("ur5")
    assert a is not b and a.body_mass.ctypes.data != b.body_mass.ctypes.data  # copies, each its own memory
    np.testing.assert_array_equal(a.body_inertia, b.body_inertia)
    entry = arms.get_model("ur5")
    lim = arms.model_limits(entry, entry.params(), a)
    lim["effort"][:] = 0.0  # the caller's own arrays: the cache keeps its values
    assert arms.model_limits(entry, entry.params(), a)["effort"].tolist() == [150, 150, 150, 28, 28, 28]
    assert counts["_load_arm"] == 1


@pytest.mark.parametrize("n", range(1, 8))
def test_serial_arm_any_n_steps_one_second_without_warning(n):
    entry = arms.get_model("serial_arm")
    plant = Plant(arms.compile_plant(entry.builder(entry.params(n=n)), np.full(n, 5.0)))
    plant.reset(np.full(n, 0.2), np.zeros(n))
    for _ in range(1000):
        plant.step(np.zeros(n))
    assert plant.n == n and plant.warnings() == {}


def test_robot_armature_parameter():
    entry = arms.get_model("xarm7")
    m = arms.compile_nominal(entry.builder(entry.params(armature=0.02)))
    np.testing.assert_allclose(m.dof_armature, 0.02)


# ------------------------------------------------------------------------------ online allocation
def _online(capacity=5, w_gen=0.2, mu=0.5):
    return LocallyWeightedNN(np.zeros((0, 2)), 1, mu, 1.0, 10.0, capacity=capacity, w_gen=w_gen, n_in=2)


def test_online_allocation_places_fields_where_the_state_goes():
    nn = _online()
    out = np.zeros(1)
    nn.evaluate(np.array([0.0, 0.0]), out)
    assert nn.n_neurons == 1 and np.allclose(nn.centers[0], [0, 0]) and out[0] == 0.0
    nn.evaluate(np.array([0.1, 0.0]), out)  # w = (1 - 0.04)^2 > w_gen: no new field
    assert nn.n_neurons == 1
    nn.evaluate(np.array([0.45, 0.0]), out)  # w = (1 - 0.81)^2 = 0.036 < w_gen
    assert nn.n_neurons == 2
    for x in np.linspace(-3, 3, 40):
        nn.evaluate(np.array([x, -x]), out)
    assert nn.n_neurons == 5  # capacity


def test_allocation_keeps_f_hat_continuous():
    nn = _online(capacity=10)
    out = np.zeros(1)
    nn.evaluate(np.array([0.0, 0.0]), out)
    nn.theta[0] = [[2.0], [1.0], [-1.0]]
    before = np.zeros(1)
    X = np.array([0.44, 0.0])
    # the prediction of the existing field at X, computed by hand: theta^T [1, X - c]
    expected = 2.0 + 0.44
    nn.evaluate(X, out)
    assert nn.n_neurons == 2
    assert np.isclose(out[0], expected)
    nn.evaluate(X, before)
    assert np.isclose(before[0], expected)  # same value with the new field in place


def test_only_active_fields_are_updated():
    nn = _online(capacity=3, mu=0.3)
    out = np.zeros(1)
    for x in (-1.0, 0.0, 1.0):
        nn.evaluate(np.array([x, 0.0]), out)
    assert nn.n_neurons == 3
    snapshot = nn.theta.copy()
    nn.evaluate(np.array([1.05, 0.0]), out)
    nn.update(np.array([5.0]), 0.01)
    changed = np.abs(nn.theta - snapshot).sum(axis=(1, 2)) > 0
    assert changed.tolist() == [False, False, True]


# ------------------------------------------------------------------------------ closed loops
ARM_SCENARIOS = ["panda_sine", "xarm7_sine", "ur5_sine", "serial_arm4_sine", "panda_model_error"]


@pytest.mark.parametrize("name", ARM_SCENARIOS)
def test_arm_keeps_every_constraint_and_learns(root, name):
    scn = scenario.load(root / "scenarios" / f"{name}.toml")
    res, r = runner.run_scenario(scn, None)
    m = r.metrics
    assert m["status"] == "ok", m["stop_reason"]
    for c, v in m["violations"].items():
        assert v == [0] * res.n, c
    assert m["engine"] == "compiled"
    per = [np.sqrt(np.mean(np.square(v))) for v in m["rms_e1_by_period"]]
    assert len(per) == 3
    assert per[1] < 0.85 * per[0], per  # the second period is clearly better than the first
    ft = [np.sqrt(np.mean(np.square(v))) for v in m["rms_f_tilde_by_period"]]
    assert ft[2] < 0.7 * ft[0], ft  # f - f_hat shrinks
    assert 1 <= m["neurons"] <= 200


def _agg(per_joint) -> float:
    """One figure for all joints: the root mean square over the joints (as docs/arms.md)."""
    return float(np.sqrt(np.mean(np.square(per_joint))))


#: The status of the no-NN ablation (f_hat = 0, same gains) of each arm scenario over its full
#: horizon, as docs/arms.md reports it: the Panda and the xArm7 break down (a barrier reached)
#: within the first second, the UR5 holds but tracks much worse.
ABLATION_STATUS = {"panda_sine": "breakdown", "ur5_sine": "ok", "xarm7_sine": "breakdown"}


@pytest.mark.parametrize("name,no_nn_status", ABLATION_STATUS.items(), ids=list(ABLATION_STATUS))
def test_the_nn_beats_the_no_nn_ablation_on_real_arms(root, name, no_nn_status):
    path = root / "scenarios" / f"{name}.toml"
    res, with_nn = runner.run_scenario(scenario.load(path), None)
    _, no_nn = runner.run_scenario(scenario.load(path, ['controller.approximator={kind="none"}']), None)
    m, m0 = with_nn.metrics, no_nn.metrics

    # With the NN, whatever the ablation did: the whole horizon, inside every constraint and
    # barrier, never near one (a margin under 0.05 counts as near-active, docs/outputs.md), and
    # tracking to well inside the barrier k1.
    assert m["status"] == "ok" and m["stop_reason"] is None, m["stop_reason"]
    assert m["steps"] == res.steps and m["t_end"] == pytest.approx(res.cfg.sim.t_end, abs=res.control_dt)
    for c, v in m["violations"].items():
        assert v == [0] * res.n, c
    for c in ("q", "qd", "tau"):
        assert min(m["min_margin"][c]) > 0.05, c
    assert (np.asarray(m["max_abs_e1"]) < 0.5 * np.asarray(res.controller.k1)).all(), m["max_abs_e1"]
    assert _agg(m["rms_e1_settled"]) < 0.01, m["rms_e1_settled"]
    assert m["neurons"] >= 1

    # Without it: the status docs/arms.md reports.
    assert m0["status"] == no_nn_status, m0["stop_reason"]
    # Over the time the ablation lasted, the NN tracked at least twice as well (rms e1 over joints).
    lasted = with_nn.series["t"] <= no_nn.series["t"][-1]
    assert _agg(with_nn.series["e1"][lasted]) < 0.5 * _agg(no_nn.series["e1"])
    if no_nn_status == "ok":
        assert with_nn.metrics["rms_e1"][0] < no_nn.metrics["rms_e1"][0]
        assert np.mean(with_nn.metrics["rms_e1"]) < 0.3 * np.mean(no_nn.metrics["rms_e1"])
    else:  # without the NN a barrier gives way early, at an error the NN never comes near
        assert m0["t_end"] < 0.25 * m["t_end"] and m0["steps"] < m0["steps_planned"]
        assert sum(sum(m0["barrier_violations"][c]) for c in ("e1", "e2", "e3")) >= 1, m0["barrier_violations"]
        assert m0["breakdown_time"] == pytest.approx(m0["t_end"] - res.control_dt)
        assert max(m["max_abs_e1"]) < 0.5 * max(m0["max_abs_e1"])
