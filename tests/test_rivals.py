"""The rivals of issue 19 (docs/rivals.md): ctc_pid, mpc, cbf_robust, cbf_lwnn and ppc, each a
registered controller with a compare preset, in the Python engine."""

import numpy as np
import pytest

import blf_mujoco
from blf_mujoco import binding, compare, runner, scenario
from blf_mujoco.build import build
from blf_mujoco.errors import OutsideDomain, ScenarioError

RIVALS = ["ctc_pid", "mpc", "cbf_robust", "cbf_lwnn", "ppc"]


def _run(name: str, presets: list[str], overrides: list[str]) -> dict:
    """Each preset on the scenario (the compare entries: the same draws), metrics by name."""
    scn = compare.load(name, overrides + ["sim.engine=python"])
    out = {}
    for e in compare.entries(scn, presets):
        setup = build(e.res)
        out[e.name] = (runner.execute(setup, None).metrics, setup.controller)
    return out


@pytest.mark.parametrize("arm", ["two_link_sine", "panda_sine"])
def test_every_rival_runs_one_second_inside_the_box(arm):
    runs = _run(arm, RIVALS, ["sim.t_end=1.0", "metrics.settle_time=0.5"])
    for name, (m, _) in runs.items():
        assert m["status"] == "ok", (name, m["stop_reason"])
        assert sum(m["violations"]["q"]) == sum(m["violations"]["qd"]) == 0, name
        assert m["breakdown_time"] is None, name


def test_ctc_pid_removes_the_steady_error_of_a_constant_disturbance_that_ctc_leaves():
    dist = 'disturbances=[{kind="step", amplitude=1.0, t_on=0.0, t_off=100.0}]'
    runs = _run("two_link_sine", ["ctc", "ctc_pid"], ["sim.t_end=4.0", "metrics.settle_time=2.0", dist])
    ctc, pid = runs["ctc"][0]["rms_e1_settled"], runs["ctc_pid"][0]["rms_e1_settled"]
    assert max(ctc) > 0.01  # 1 N m through M^-1 / kp: a steady offset
    assert max(pid) < 0.1 * max(ctc)


def test_anti_windup_keeps_the_integral_bounded_under_saturation():
    # tau_d far below gravity on joint 1: the command saturates and the error persists.
    common = ["sim.t_end=1.5", "metrics.settle_time=0.5", "constraints.tau_d=[3.0, 5.0]"]
    z = {}
    for aw in ("conditional", "none"):
        tab = f'controller={{kind="ctc_pid",kp=75.0,kd=15.0,ki=125.0,anti_windup="{aw}"}}'
        r = blf_mujoco.run("two_link_sine", common + [tab, "sim.engine=python"])
        z[aw] = np.abs(r.series["z"]).max(axis=0)
        if aw == "conditional":
            assert r.metrics["integral_held_fraction"] > 0.1
    assert z["conditional"][0] < 0.1 * z["none"][0]
    assert z["conditional"][0] < 0.1  # rad s: held as soon as the command saturates


def test_mpc_keeps_the_box_on_a_reference_that_leaves_it_where_ctc_does_not():
    res = scenario.resolve(scenario.load("two_link_sine"))
    over = binding.bind(res, "infeasible", 1.1, "test")
    runs = _run("two_link_sine", ["mpc", "ctc"], ["sim.t_end=4.0", "metrics.settle_time=1.0"] + over)
    mpc, ctc = runs["mpc"][0], runs["ctc"][0]
    assert sum(ctc["violations"]["q"]) > 0
    assert sum(mpc["violations"]["q"]) == sum(mpc["violations"]["qd"]) == 0
    assert mpc["mpc_qp_failures"] == 0 and mpc["max_abs_tau"] is not None


def test_cbf_robust_under_model_error_has_fewer_q_violations_than_cbf_qp():
    runs = _run("two_link_sine", ["cbf_qp", "cbf_robust"],
                ["sim.t_end=8.0", "metrics.settle_time=2.0", "nominal.mass_scale=0.8"])
    plain, robust = runs["cbf_qp"][0], runs["cbf_robust"][0]
    assert sum(plain["violations"]["q"]) > 0  # the nominal model predicts its own command exactly
    assert sum(robust["violations"]["q"]) < sum(plain["violations"]["q"])
    assert robust["cbf_filter_active_fraction"] > 0 and robust["cbf_qp_failures"] == 0


def test_cbf_robust_rows_hold_for_every_declared_model_error():
    # One step's torque meets each condition for the worst d: with eps = 0.25 on both signs.
    setup = build(compare.entries(compare.load("two_link_sine", ["sim.engine=python"]), ["cbf_robust"])[0].res)
    c = setup.controller
    q, qd = np.array([1.0, -0.9]), np.array([1.5, -1.5])
    from blf_mujoco.references import RefSample

    ref = RefSample(2)
    tau = np.zeros(2)
    c.reset(q, qd, ref)
    c.compute(0.0, q, qd, ref, tau)
    at = c._A @ tau
    for s in (1 - c.mass_error, 1 + c.mass_error):
        qdd = c._f0 + s * at
        lhs = c._a * qdd[c._row_joint]
        assert np.all(lhs <= c._c + 1e-6 + c.slack_q.max() + c.slack_qd.max())


def test_cbf_lwnn_learns_the_model_error_and_tracks_better_than_cbf_qp():
    runs = _run("two_link_sine", ["cbf_qp", "cbf_lwnn"],
                ["sim.t_end=3.0", "metrics.settle_time=1.0", "nominal.mass_scale=0.8"])
    (plain, _), (lw, ctrl) = runs["cbf_qp"], runs["cbf_lwnn"]
    assert max(lw["rms_e1_settled"]) < 0.2 * max(plain["rms_e1_settled"])
    assert ctrl.learned.approximator.n_neurons > 0 and np.abs(ctrl.learned.d_hat).max() > 0


def test_ppc_initial_error_outside_its_funnel_is_outside_its_domain():
    # The ppc preset's funnel starts at the BLF's k1 = 0.2 rad: an initial error of 0.3 rad is outside it.
    scn = compare.load("two_link_sine", ["initial.q=[0.0, 0.0]"])
    with pytest.raises(OutsideDomain, match="e1"):
        build(compare.entries(scn, ["ppc"])[0].res)
    with pytest.raises(ScenarioError, match="rho1_inf"):
        blf_mujoco.run("two_link_sine", ['controller={kind="ppc",rho1_0=0.2,rho1_inf=0.3,rho2_0=1.0,'
                                         'rho2_inf=0.5,k1=0.2,k2=1.0}'])


def test_rival_parameters_are_validated():
    for tab, key in (('{kind="ctc_pid",kp=1.0,kd=1.0,ki=2.0}', "controller.ki"),
                     ('{kind="mpc",stage=0.0001}', "controller.stage"),
                     ('{kind="mpc",horizen=3}', "horizen"),
                     ('{kind="cbf_robust",kp=25.0,kd=10.0,mass_error=1.5}', "mass_error"),
                     ('{kind="cbf_lwnn",kp=25.0,kd=10.0,bandwidth=1e5}', "controller.bandwidth")):
        with pytest.raises(ScenarioError, match=key):
            blf_mujoco.run("panda_sine", [f"controller={tab}", "sim.t_end=0.01", "metrics.settle_time=0.005"])
