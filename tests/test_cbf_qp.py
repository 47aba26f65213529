"""The CBF-QP safety filter (kind cbf_qp): it keeps the position, velocity and torque box where the
QP is feasible, acts where the nominal law alone would leave the box, reports its slack when the
torque bound makes the box unreachable, validates its parameters and never touches the plant."""

import gc

import mujoco
import numpy as np
import pytest

import blf_mujoco
import blf_mujoco.controllers.cbf_qp  # noqa: F401  (registers the kind until controllers/__init__ does)
from blf_mujoco import runner, scenario
from blf_mujoco.errors import ScenarioError
from blf_mujoco.references import RefSample

pytest.importorskip("qpsolvers")
pytest.importorskip("daqp")

SHORT = ["sim.t_end=2.0", "metrics.settle_time=1.0"]
PANDA_OFF = "initial.q=[0.5, -0.3, 0.5, -1.8, 0.5, 1.5, 1.3]"  # off the reference: a large transient


def _run(name, ctrl, extra=()):
    return blf_mujoco.run(name, [f"controller={ctrl}", *SHORT, *extra])


def _viol(r):
    """Steps outside the box (q, q') and commands beyond tau_d (saturation)."""
    m = r.metrics
    return {"q": sum(m["violations"]["q"]), "qd": sum(m["violations"]["qd"]), "tau": sum(m["saturation_steps"])}


def _assert_box_kept(r):
    assert _viol(r) == {"q": 0, "qd": 0, "tau": 0}, r.metrics["violations"]
    m = r.metrics
    assert m["cbf_qp_failures"] == 0 and m["cbf_infeasible_steps"] == 0 and m["cbf_worst_slack"] == 0.0
    assert np.all(np.asarray(r.series["feasible"]) == 1.0)


@pytest.mark.parametrize("name", ["paper_one_link_corrected", "two_link_sine", "panda_sine"])
def test_tracking_inside_the_box_keeps_it(name):
    r = _run(name, '{kind="cbf_qp",kp=25.0,kd=10.0}')
    assert r.status == "ok"
    _assert_box_kept(r)
    m = r.metrics
    assert m["cbf_solver"] == "daqp" and 0.0 <= m["cbf_filter_active_fraction"] <= 1.0
    for key in ("e1", "tau_nom", "tau_correction", "slack_qd", "slack_q", "feasible"):
        assert np.asarray(r.series[key]).shape[1] == len(m["rms_e1"]), key
    # tau_correction is what the filter changed: tau = tau_nom + tau_correction.
    s = r.series
    np.testing.assert_allclose(np.asarray(s["tau_nom"]) + np.asarray(s["tau_correction"]), np.asarray(s["tau"]),
                               atol=1e-9)


@pytest.mark.parametrize("name, extra", [
    ("paper_one_link_corrected", []),  # e1(0) = -0.3 rad: kp = 400 drives q' past b2 = 1 rad/s
    ("two_link_sine", ["initial.q=[0.5,-0.8]"]),
    ("panda_sine", [PANDA_OFF]),
])
def test_the_filter_acts_where_the_nominal_law_leaves_the_box(name, extra):
    alone = _run(name, '{kind="ctc",kp=400.0,kd=40.0}', extra)
    assert alone.status == "violated" and _viol(alone)["qd"] > 0  # the nominal law leaves the box
    r = _run(name, '{kind="cbf_qp",kp=400.0,kd=40.0}', extra)
    assert r.status == "ok"
    _assert_box_kept(r)
    assert r.metrics["cbf_filter_active_fraction"] > 0.01
    assert r.metrics["cbf_max_correction"] > 1.0


def test_pd_gravity_nominal_and_quadratic_velocity_barrier_keep_the_box():
    extra = ["initial.q=0.8", "initial.qd=0.95"]  # heading for the edge q = b1 = 1 rad near q' = b2
    r = _run("paper_one_link_corrected", '{kind="cbf_qp",nominal="pd_gravity",kp=100.0,kd=1.0,'
                                         'velocity_barrier="quadratic",alpha1=5.0,alpha2=5.0}', extra)
    _assert_box_kept(r)
    assert r.metrics["cbf_filter_active_fraction"] > 0.0 and r.metrics["max_abs_q"][0] < 1.0


def test_an_unreachable_box_is_reported_through_the_slack():
    # tau_d = 3 N m cannot hold the link against gravity (4.9 cos q N m): the CBF conditions cannot
    # all hold, the slack takes up the difference, the box is left and the run says so.
    r = _run("paper_one_link_corrected", '{kind="cbf_qp",kp=25.0,kd=10.0}', ["constraints.tau_d=3.0"])
    m = r.metrics
    assert r.status == "violated" and _viol(r)["tau"] == 0  # the torque bound is hard
    assert m["cbf_worst_slack"] > 1.0 and m["cbf_infeasible_steps"] > 0 and m["cbf_qp_failures"] == 0
    feasible = np.asarray(r.series["feasible"])[:, 0]
    slack = np.asarray(r.series["slack_q"])[:, 0] + np.asarray(r.series["slack_qd"])[:, 0]
    assert np.all((feasible == 0.0) == (slack > 1e-6))
    assert feasible.min() == 0.0


def _build(ctrl, name="two_link_sine", extra=()):
    scn = scenario.load(name, [f"controller={ctrl}", *extra])
    return runner.build(scenario.resolve(scn))


@pytest.mark.parametrize("ctrl, key", [
    ('{kind="cbf_qp",kp=-1.0,kd=10.0}', "controller.kp"),
    ('{kind="cbf_qp",kp=25.0,kd=0.0}', "controller.kd"),
    ('{kind="cbf_qp",kp=25.0}', "controller.kd"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,alpha1=0.0}', "controller.alpha1"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,rho=-5.0}', "controller.rho"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,nominal="lqr"}', "controller.nominal"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,solver="cvxopt"}', "controller.solver"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,margin=1.0}', "controller.margin"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,gain=1.0}', "controller.gain"),
    ('{kind="cbf_qp",kp=[1.0,2.0,3.0],kd=10.0}', "controller.kp"),
    ('{kind="cbf_qp",kp=25.0,kd=10.0,alpha_v=5000.0}', "controller.alpha_v"),  # alpha_v dt >= 1
])
def test_bad_parameters_are_one_line_scenario_errors(ctrl, key):
    with pytest.raises(ScenarioError) as info:
        blf_mujoco.run("two_link_sine", [f"controller={ctrl}", *SHORT])
    text = str(info.value)
    assert "\n" not in text and f"{key}:" in text, text


def test_the_controller_gets_only_its_context_never_the_plant():
    setup = _build('{kind="cbf_qp",kp=25.0,kd=10.0}')
    c, plant = setup.controller, setup.plant
    assert c.model is setup.nominal and c.model.data is not plant.data and c.model.model is not plant.model
    # Nothing reachable from the controller is the plant, its MjData or MjModel, or a view into them.
    forbidden = {id(plant), id(plant.data), id(plant.model)}
    plant_buffers = {id(plant.data.qpos), id(plant.data.qvel), id(plant.data.ctrl)}
    seen, stack = set(), [c]
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, type) or type(o).__name__ == "module":
            continue
        seen.add(id(o))
        assert id(o) not in forbidden, o
        if isinstance(o, np.ndarray):
            assert id(o) not in plant_buffers and (o.base is None or id(o.base) not in plant_buffers)
            continue
        if isinstance(o, (mujoco.MjData, mujoco.MjModel)):
            continue  # the nominal model's own (checked above)
        stack.extend(gc.get_referents(o))
    # And the torque depends only on the arguments: corrupting the plant's state changes nothing.
    n = c.n
    ref = RefSample(n)
    ref.yd[:], ref.yd_dot[:] = [0.1, 0.2], [0.0, 0.1]
    q, qd = np.array([0.3, -0.2]), np.array([0.5, -0.4])
    tau1, tau2 = np.zeros(n), np.zeros(n)
    c.reset(q, qd, ref)
    c.compute(0.0, q, qd, ref, tau1)
    plant.data.qpos[:] = 5.0
    plant.data.qvel[:] = -7.0
    mujoco.mj_forward(plant.model, plant.data)
    c.reset(q, qd, ref)
    c.compute(0.0, q, qd, ref, tau2)
    np.testing.assert_array_equal(tau1, tau2)


def test_the_qp_solution_satisfies_the_cbf_conditions_of_the_nominal_model():
    """One step by hand: the torque meets each condition of docs/cbf_qp.md with q'' from M^-1."""
    setup = _build('{kind="cbf_qp",kp=400.0,kd=40.0,margin=0.0}')
    c, nom = setup.controller, setup.nominal
    ref = RefSample(2)
    ref.yd[:] = [-0.3, 0.0]
    q, qd = np.array([1.1, 0.5]), np.array([1.5, -1.9])  # near the upper position and velocity edges
    tau = np.zeros(2)
    c.reset(q, qd, ref)
    c.compute(0.0, q, qd, ref, tau)
    bias, passive = np.zeros(2), np.zeros(2)
    M = nom.dynamics(q, qd, bias, passive).copy()
    qdd = np.linalg.solve(M, tau - bias + passive)
    b1, b2, cq = setup.resolved.b1, setup.resolved.b2, setup.resolved.q_center
    a1, a2, av = c.alpha1, c.alpha2, c.alpha_v
    tol = 1e-6
    assert np.all(np.abs(tau) <= setup.resolved.tau_d)
    assert np.all(-qdd + av * (b2 - qd) >= -c.slack_qd - tol)
    assert np.all(qdd + av * (b2 + qd) >= -c.slack_qd - tol)
    hp, hm = b1 - (q - cq), b1 + (q - cq)
    assert np.all(-qdd - (a1 + a2) * qd + a1 * a2 * hp >= -c.slack_q - tol)
    assert np.all(qdd + (a1 + a2) * qd + a1 * a2 * hm >= -c.slack_q - tol)
    assert c.tau_correction.max() > 0 or c.tau_correction.min() < 0  # the filter acted here


def test_signals_are_written_in_place():
    c = _build('{kind="cbf_qp",kp=25.0,kd=10.0}').controller
    arrays = {k: v for k, v in c.signals.items()}
    ref = RefSample(2)
    for k in range(3):
        c.compute(0.001 * k, np.array([0.1, 0.2]), np.array([0.3, 0.1]), ref, np.zeros(2))
    assert all(c.signals[k] is v for k, v in arrays.items())
    with pytest.raises(AttributeError, match="recorded signal"):
        c.tau_nom = np.zeros(2)
