"""The ``cartesian`` reference kind (blf_mujoco/references/cartesian.py): an end-effector circle or
waypoints IK'd on the scenario's own model (ReferenceContext) into a C2 joint spline. The end
effector lies on the path at the IK instants (forward kinematics), the spline's derivatives are
consistent, it starts at rest, the shipped panda_circle runs the same in both engines, an
unreachable path is a one-line error naming its key, and the old keys that repeated the
scenario's model and initial state are one line saying the rule."""

import mujoco
import numpy as np
import pytest
from test_engines import assert_same_run

from blf_mujoco import build, runner, scenario
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.references import RefSample, build_reference, cartesian, get_reference
from blf_mujoco.schema import broadcast_per_joint, validate_table

Q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]  # panda_circle's initial.q
CIRCLE = {"kind": "cartesian", "frame": "panda_hand_tcp",
          "center": [0.36702, 0.0, 0.48687], "radius": 0.06, "normal": [0.0, 0.0, 1.0],
          "period": 4.0, "turns": 0.5, "ramp": 1.0}


@pytest.fixture(scope="module")
def ctx():
    """panda_circle's ReferenceContext: the Panda's nominal compile (made once), initial.q."""
    c = build.reference_context(scenario.resolve(scenario.load("panda_circle")))
    assert c.q0.tolist() == Q0 and c.model.nq == 7
    return c


def _ref(table: dict, ctx):
    p = validate_table(get_reference(table["kind"]).params, table, "reference")
    return build_reference(broadcast_per_joint(p, ctx.n, "reference"), ctx)


@pytest.fixture(scope="module")
def circle(ctx):
    return _ref(CIRCLE, ctx)


def _tcp(ref, q):
    d = mujoco.MjData(ref.model)
    return np.array([cartesian._fk(ref.model, d, qi, ref.frame_kind, ref.frame_id) for qi in q])


def _eval(ref, t):
    out = [np.zeros((len(t), ref.n)) for _ in range(3)]
    ref._fill_times(np.asarray(t, float), *out)
    return out


def test_the_tcp_is_on_the_circle_at_the_ik_instants(circle):
    yd, _, _ = _eval(circle, circle.t_ik)
    np.testing.assert_allclose(yd, circle.q_ik, atol=1e-12)  # the spline passes through the IK samples
    p = _tcp(circle, yd)
    c = np.array(CIRCLE["center"])
    assert np.abs(p - circle.p_ik).max() < 1e-3 * 1e-2 + 1e-5  # well inside the 1 mm tolerance
    r = np.linalg.norm((p - c)[:, :2], axis=1)
    assert np.abs(r - 0.06).max() < 1e-3 and np.abs(p[:, 2] - c[2]).max() < 1e-3
    # half a turn: from the start (-x of the centre) to the opposite point (+x)
    assert np.linalg.norm(p[0] - (c - [0.06, 0, 0])) < 1e-3 and np.linalg.norm(p[-1] - (c + [0.06, 0, 0])) < 1e-3


def test_between_the_samples_the_spline_stays_near_the_circle(circle):
    t = np.linspace(0.0, circle.t_ik[-1], 2001)
    p = _tcp(circle, _eval(circle, t)[0])
    r = np.linalg.norm((p - CIRCLE["center"])[:, :2], axis=1)
    assert np.abs(r - 0.06).max() < 1e-3


def test_derivatives_are_consistent_and_it_starts_and_ends_at_rest(circle):
    h = 1e-6
    t = np.linspace(0.0123, circle.t_ik[-1] - 0.0123, 397)
    y, yd, ydd = _eval(circle, t)
    yp, ydp, _ = _eval(circle, t + h)
    ym, ydm, _ = _eval(circle, t - h)
    np.testing.assert_allclose((yp - ym) / (2 * h), yd, atol=1e-6)
    np.testing.assert_allclose((ydp - ydm) / (2 * h), ydd, atol=1e-4)
    s = circle.sample(0.0, RefSample(7))
    np.testing.assert_allclose(s.yd, Q0, atol=1e-3)
    assert np.abs(s.yd_dot).max() == 0.0
    end = circle.sample(circle.t_ik[-1] + 1.0, RefSample(7))
    assert np.abs(end.yd_dot).max() == 0.0 and np.abs(end.yd_ddot).max() == 0.0


def test_the_ik_runs_on_the_scenarios_model_from_its_initial_q(ctx, circle):
    """The context's model is the one the IK used (no second compile), and its seed initial.q:
    y_d(0) is the initial pose, so the TCP starts where the arm is."""
    assert circle.model is ctx.model
    np.testing.assert_allclose(circle.q_ik[0], Q0, atol=1e-6)
    setup = runner.build(scenario.resolve(scenario.load("panda_circle", ["sim.t_end=0.05"])))
    assert setup.reference.model is setup.nominal.model  # the build's nominal compile, not another


@pytest.mark.parametrize("key,value", [("model", '"panda"'), ("q0", "[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]"),
                                       ("model_params", "{}")])
def test_the_keys_that_repeated_the_scenario_are_one_line_saying_the_rule(key, value):
    with pytest.raises(ScenarioError) as e:
        scenario.load("panda_circle", [f"reference.{key}={value}"])
    msg = str(e.value)
    assert e.value.key == f"reference.{key}" and "\n" not in msg
    assert "unknown key: the cartesian reference takes the model and the IK's first seed from the scenario " \
           f"([model], initial.q); remove reference.{key}" in msg


def test_waypoints_put_the_tcp_on_each_point(ctx):
    pts = [[0.307, 0.0, 0.487], [0.307, 0.05, 0.45], [0.35, 0.05, 0.45]]
    ref = _ref({"kind": "cartesian", "frame": "panda_hand_tcp", "points": pts, "t": [0.0, 1.0, 2.0]}, ctx)
    at = [int(np.argmin(np.abs(ref.t_ik - tk))) for tk in (0.0, 1.0, 2.0)]
    np.testing.assert_allclose(_tcp(ref, ref.q_ik[at]), pts, atol=1e-3)
    assert np.abs(ref.sample(1.0, RefSample(7)).yd_dot).max() < 1e-2  # at rest at each point


def test_an_unreachable_circle_is_a_one_line_error_naming_the_key(ctx):
    with pytest.raises(ConfigValueError, match=r"reference\.radius") as exc:
        _ref(dict(CIRCLE, radius=5.0), ctx)
    assert "t = 0 s" in str(exc.value) and "point (" in str(exc.value) and "\n" not in str(exc.value)
    scn = scenario.load("panda_circle", ["reference.radius=5.0"])
    with pytest.raises(ScenarioError, match=r"reference\.radius.*IK residual") as exc:
        runner.run_scenario(scn, None)
    assert "\n" not in str(exc.value)


def test_bad_parameters_name_their_key(ctx):
    with pytest.raises(ConfigValueError, match=r"reference\.frame"):
        _ref(dict(CIRCLE, frame="no_such_body"), ctx)
    with pytest.raises(ConfigValueError, match=r"reference\.ramp"):
        _ref(dict(CIRCLE, ramp=10.0), ctx)


def test_no_part_of_the_path_hides_between_ik_instants(ctx):
    with pytest.raises(ConfigValueError, match=r"less than 8 IK instants a turn") as e:
        _ref(dict(CIRCLE, period=0.05, ramp=0.01), ctx)
    assert e.value.key == "reference.period"
    way = {k: v for k, v in CIRCLE.items() if k not in ("center", "radius", "normal", "period", "turns", "ramp")}
    with pytest.raises(ConfigValueError, match=r"lasts 0\.0005 s, less than sample_dt = 0\.01 s") as e:
        _ref(dict(way, points=[[0.4, 0.0, 0.5], [0.41, 0.0, 0.5], [0.4, 0.0, 0.5]], t=[0.0, 0.0005, 2.0]), ctx)
    assert e.value.key == "reference.t[1]"


def test_panda_circle_runs_in_both_engines_bit_for_bit():
    runs = {}
    for engine in ("compiled", "python"):
        scn = scenario.load("panda_circle", ["sim.t_end=0.6", "metrics.settle_time=0.3", f'sim.engine="{engine}"'])
        runs[engine] = runner.run_scenario(scn, None)[1]
    assert runs["compiled"].metrics["engine"] == "compiled" and runs["python"].metrics["engine"] == "python"
    assert runs["compiled"].status == "ok", runs["compiled"].stop_reason
    assert all(v == 0 for vs in runs["compiled"].metrics["violations"].values() for v in vs)
    assert_same_run(runs["compiled"], runs["python"])
