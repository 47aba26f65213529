"""Learning measured off the trajectory (docs/outputs.md, "Learning off the trajectory"): M^-1 e3
with the plant's true M for scoring, the held-out set over D, the least-squares floor of the
approximator, the distance of theta to its best fit, and the excitation per field."""

import numpy as np
import pytest

from blf_mujoco import runner, scenario

_TIMING = {"wall_time_s", "realtime_factor", "engine", "nn_time_share"}


def _run(name, overrides, engine="auto"):
    return runner.run_scenario(scenario.load(name, overrides + [f'sim.engine="{engine}"']), None)[1]


# ------------------------------------------------------------------ M^-1 e3 with the true M
def test_true_m_minv_e3_is_the_nominal_one_without_model_error():
    r = _run("paper_one_link_corrected", ["sim.t_end=2", "metrics.settle_time=1"])
    s, m = r.series, r.metrics
    np.testing.assert_array_equal(s["minv_e3_true"], s["minv_e3"])
    assert m["rms_f_tilde_eff_true_m_settled"] == m["rms_f_tilde_eff_settled"]
    assert m["rms_f_u_tilde_eff_settled"] == m["rms_f_tilde_eff_settled"]


def test_true_m_minv_e3_differs_under_model_error_and_is_m_inverse_e3():
    r = _run("paper_one_link_corrected", ["sim.t_end=2", "metrics.settle_time=1", "nominal.mass_scale=0.8"])
    s, m = r.series, r.metrics
    e3, true, nominal = s["e3"][:, 0], s["minv_e3_true"][:, 0], s["minv_e3"][:, 0]
    live = np.abs(e3) > 1e-6
    assert live.sum() > 100
    # one link: M is a scalar; the nominal model is 0.8 x the plant, so M_n^-1 e3 = M^-1 e3 / 0.8
    np.testing.assert_allclose(nominal[live], true[live] / 0.8, rtol=1e-9)
    assert m["rms_f_tilde_eff_true_m_settled"] != m["rms_f_tilde_eff_settled"]


def test_true_m_minv_e3_is_the_same_in_both_engines_under_model_error():
    ov = ["sim.t_end=1.5", "metrics.settle_time=0.5", "nominal.mass_scale=0.8", "plant.payload.mass=0.3",
          "plant.payload.t_on=0.7"]
    py, cc = _run("two_link_sine", ov, "python"), _run("two_link_sine", ov, "compiled")
    np.testing.assert_array_equal(py.series["minv_e3_true"], cc.series["minv_e3_true"])
    for key in ("rms_f_tilde_eff_true_m_settled", "rms_f_u_tilde_eff_settled"):
        assert py.metrics[key] == cc.metrics[key]


def test_controllers_without_e3_neither_compute_nor_record_it():
    r = _run("paper_one_link_corrected", ["sim.t_end=0.5", 'controller={kind="pd", kp=25.0, kd=10.0}'])
    assert "minv_e3_true" not in r.series and "rms_f_tilde_eff_true_m_settled" not in r.metrics
