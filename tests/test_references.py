"""The reference kinds multisine, waypoints and table (blf_mujoco/references/): analytic
derivatives consistent with y_d, block evaluation equal to single instants, their shape checks
as one-key errors, the box check, and both engines bit for bit on each kind."""

import numpy as np
import pytest
from test_engines import assert_same_run

from blf_mujoco import runner, scenario
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.references import (
    Multisine,
    ReferenceContext,
    RefSample,
    Sinusoid,
    Table,
    build_reference,
    cubic_spline,
    get_reference,
    load_table,
)
from blf_mujoco.schema import broadcast_per_joint, validate_table

TABLE = scenario.SCENARIOS_DIR / "data" / "two_link_table.csv"


def _ref(table: dict, n: int):
    p = validate_table(get_reference(table["kind"]).params, table, "reference")
    return build_reference(broadcast_per_joint(p, n, "reference"), ReferenceContext(n, 1e-3))


MULTI = {"kind": "multisine", "offset": [0.1, -0.2, 0.0],
         "amplitudes": [[0.2, 0.05], [0.1, -0.03], [0.0, 0.3]],
         "frequencies": [[0.5, 2.0], [1.0, 3.0], [0.7, 1.4]], "phases": [[0.0, 1.0]]}
WAY = {"kind": "waypoints", "q": [[0.0, 0.0, 0.0], [0.5, -0.2, 0.1], 0.3, [0.0, 0.0, 0.0]],
       "t": [0.0, 1.0, 2.5, 4.0]}
WAY_LOOP = dict(WAY, loop=True)


def _table_ref(n=2):
    return _ref({"kind": "table", "file": str(TABLE)}, n)


def _kinds():
    return {"multisine": _ref(MULTI, 3), "waypoints": _ref(WAY, 3), "waypoints_loop": _ref(WAY_LOOP, 3),
            "table": _table_ref(), "table_natural": _ref({"kind": "table", "file": str(TABLE),
                                                          "boundary": "natural"}, 2)}


def _eval(ref, t):
    out = [np.zeros((len(t), ref.n)) for _ in range(3)]
    ref._fill_times(np.asarray(t, float), *out)
    return out


@pytest.mark.parametrize("name", list(_kinds()))
def test_derivatives_are_consistent(name):
    ref = _kinds()[name]
    h = 1e-6
    # Away from the waypoints/knots (where y_d'' of a quintic or spline is only C0/C1 in the
    # next derivative) central differences are O(h^2).
    t = np.linspace(0.0123, 11.9, 977)
    y, yd, ydd = _eval(ref, t)
    yp, ydp, _ = _eval(ref, t + h)
    ym, ydm, _ = _eval(ref, t - h)
    np.testing.assert_allclose((yp - ym) / (2 * h), yd, atol=2e-7)
    np.testing.assert_allclose((ydp - ydm) / (2 * h), ydd, atol=2e-6)


@pytest.mark.parametrize("name", list(_kinds()))
def test_fill_equals_sample_and_blocks_of_any_size_agree(name):
    ref = _kinds()[name]
    dt, steps = 1e-3, 9000
    whole = [np.zeros((steps, ref.n)) for _ in range(3)]
    ref.fill(0, dt, *whole)
    for B in (1, 7, 4096):
        parts = [np.zeros((steps, ref.n)) for _ in range(3)]
        for k0 in range(0, steps, B):
            b = min(B, steps - k0)
            ref.fill(k0, dt, *(p[k0:k0 + b] for p in parts))
        for a, b in zip(whole, parts):
            np.testing.assert_array_equal(a, b)
    s = RefSample(ref.n)
    for k in (0, 1, 999, 1000, 2500, 4095, 4096, 8999):
        ref.sample(k * dt, s)
        np.testing.assert_array_equal(s.yd, whole[0][k])
        np.testing.assert_array_equal(s.yd_dot, whole[1][k])
        np.testing.assert_array_equal(s.yd_ddot, whole[2][k])


def test_multisine_is_its_sum_and_has_its_bounds_and_period():
    ref = _ref(MULTI, 3)
    t = np.linspace(0, 20, 2001)
    y, _, _ = _eval(ref, t)
    a, w = np.array(MULTI["amplitudes"]), np.array(MULTI["frequencies"])
    p = np.array([[0.0, 1.0]] * 3)
    expect = np.array(MULTI["offset"]) + (a * np.sin(w * t[:, None, None] + p)).sum(axis=2)
    np.testing.assert_allclose(y, expect, atol=1e-14)
    A, Y = ref.bounds()
    np.testing.assert_allclose(A, np.abs(MULTI["offset"]) + np.abs(a).sum(1))
    np.testing.assert_allclose(Y, np.abs(a * w).sum(1))
    # 0.5, 2, 1, 3, 0.7, 1.4 = 0.1 x (5, 20, 10, 30, 7, 14): period 2 pi / 0.1.
    assert ref.period() == pytest.approx(2 * np.pi / 0.1)
    one_row = _ref({"kind": "multisine", "amplitudes": [0.3], "frequencies": [1.0]}, 2)
    assert one_row.period() == pytest.approx(2 * np.pi) and one_row.a.shape == (2, 1)
    assert _ref({"kind": "multisine", "amplitudes": [[0.1, 0.1]], "frequencies": [[1.0, np.sqrt(2)]]}, 1).period() is None


def test_waypoints_pass_through_their_points_at_rest_and_hold_or_loop():
    ref, loop = _ref(WAY, 3), _ref(WAY_LOOP, 3)
    q = np.array([[0.0, 0.0, 0.0], [0.5, -0.2, 0.1], [0.3, 0.3, 0.3], [0.0, 0.0, 0.0]])
    y, yd, ydd = _eval(ref, WAY["t"])
    np.testing.assert_allclose(y, q, atol=1e-15)
    assert np.abs(yd).max() < 1e-15 and np.abs(ydd).max() < 1e-12
    # Holds the last point after the last time; the loop repeats the cycle.
    y, yd, _ = _eval(ref, [4.0, 5.0, 100.0])
    np.testing.assert_array_equal(y, np.zeros((3, 3)))
    np.testing.assert_array_equal(yd, np.zeros((3, 3)))
    t = np.linspace(0, 4, 401)
    for a, b in zip(_eval(loop, t), _eval(loop, t + 8.0)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert loop.period() == 4.0 and ref.period() is None
    # The bounds are exact: y_d at the waypoints, y_d' = 15/8 step/duration at mid-segment.
    A, Y = ref.bounds()
    np.testing.assert_allclose(A, np.abs(q).max(0))
    np.testing.assert_allclose(Y, [0.5 * 1.875, 0.5 / 1.5 * 1.875, 0.3 / 1.5 * 1.875])
    dense = _eval(ref, np.linspace(0, 4, 400_001))
    assert (np.abs(dense[1]).max(0) <= Y + 1e-12).all() and np.allclose(np.abs(dense[1]).max(0), Y, rtol=1e-6)
    np.testing.assert_allclose(ref.peak_acceleration(4.0), np.abs(dense[2]).max(0), rtol=1e-6)


def test_the_table_spline_reproduces_its_knots_and_is_c2():
    t, q = load_table(str(TABLE), 2)
    ref = Table(t, q)
    y, yd, ydd = _eval(ref, t[:-1])
    np.testing.assert_allclose(y, q[:-1], atol=1e-15)
    # C1 and C2 at the inner knots: left limit of segment k-1 = value of segment k.
    c0, c1, c2, c3 = ref.coef
    h = np.diff(t)[:, None]
    left = [c0 + h * (c1 + h * (c2 + h * c3)), c1 + h * (2 * c2 + h * 3 * c3), 2 * c2 + h * 6 * c3]
    right = [c0, c1, 2 * c2]
    for lft, rgt in zip(left, right):
        np.testing.assert_allclose(lft[:-1], rgt[1:], atol=1e-12)
    np.testing.assert_allclose(left[0][-1], q[-1], atol=1e-14)
    assert np.abs(c1[0]).max() < 1e-15 and np.abs(left[1][-1]).max() < 1e-12  # clamped: at rest at both ends
    # The bounds are the extremes of the spline (closed form against a dense sampling).
    A, Y = ref.bounds()
    dense = _eval(ref, np.linspace(0, t[-1], 200_001))
    assert (np.abs(dense[0]).max(0) <= A + 1e-14).all() and np.allclose(np.abs(dense[0]).max(0), A, rtol=1e-6)
    assert (np.abs(dense[1]).max(0) <= Y + 1e-14).all() and np.allclose(np.abs(dense[1]).max(0), Y, rtol=1e-6)


@pytest.mark.parametrize("boundary", ["clamped", "natural"])
def test_the_spline_is_scipys(boundary):
    interp = pytest.importorskip("scipy.interpolate")
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.1, 1.0, 30)) - 0.1
    t[0] = 0.0
    q = rng.normal(size=(30, 3))
    cs = interp.CubicSpline(t, q, bc_type=boundary)
    ours = cubic_spline(t, q, boundary)
    np.testing.assert_allclose(ours, cs.c[::-1], atol=1e-9)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("text,match", [
    ("t,q1,q2\n0,0,0\n1,0.1,0.2\n1,0.2,0.3\n", "must increase"),
    ("0,0,0\n1,0.1,0.2\n0.5,0.2,0.3\n", "must increase"),
    ("0,0\n1,0.1\n2,0.2\n", "expected 2 q columns"),
    ("0,0,0\n1,nan,0.2\n2,0.2,0.3\n", "NaN"),
    ("0,0,0\n1,0.1\n", "rows of different lengths"),
    ("0,0,0\n1,x,0\n", "cannot read"),
    ("0.5,0,0\n1,0.1,0.2\n", "first time must be 0"),
    ("0,0,0\n", "at least 2 rows"),
])
def test_bad_tables_raise_one_key_errors(tmp_path, text, match):
    with pytest.raises(ConfigValueError, match=match) as e:
        _ref({"kind": "table", "file": _write(tmp_path, "x.csv", text)}, 2)
    assert e.value.key == "reference.file"


def test_missing_or_odd_table_files(tmp_path):
    for file, match in [(str(tmp_path / "nope.csv"), "no such file"), (_write(tmp_path, "x.json", "{}"), ".csv or .npz")]:
        with pytest.raises(ConfigValueError, match=match) as e:
            _ref({"kind": "table", "file": file}, 2)
        assert e.value.key == "reference.file"
    npz = tmp_path / "x.npz"
    np.savez(npz, t=np.array([0.0, 1.0, 2.0]), q=np.array([[0.0, 0.0], [0.1, 0.2], [0.0, 0.1]]))
    assert _ref({"kind": "table", "file": str(npz)}, 2).n == 2
    np.savez(npz, t=np.array([0.0, 1.0]))
    with pytest.raises(ConfigValueError, match="no array 'q'"):
        _ref({"kind": "table", "file": str(npz)}, 2)


@pytest.mark.parametrize("table,key,match", [
    ({"kind": "multisine", "amplitudes": [[0.1], [0.2]], "frequencies": [[1.0]]}, "reference.amplitudes", "expected 3 rows"),
    ({"kind": "multisine", "amplitudes": [[0.1, 0.2], [0.1]], "frequencies": [[1.0]]}, "reference.amplitudes", "different lengths"),
    ({"kind": "multisine", "amplitudes": [[0.1, 0.2]], "frequencies": [[1.0]]}, "reference.frequencies", "expected 2 terms"),
    ({"kind": "multisine", "amplitudes": [[0.1]], "frequencies": [[1.0]], "phases": [[0.0], [0.0]]}, "reference.phases", "expected 3 rows"),
    ({"kind": "multisine", "amplitudes": [], "frequencies": []}, "reference.amplitudes", "expected"),
    ({"kind": "waypoints", "q": [0.0], "t": [0.0]}, "reference.q", "at least 2"),
    ({"kind": "waypoints", "q": [0.0, 0.1], "t": [0.0]}, "reference.t", "expected 2 times"),
    ({"kind": "waypoints", "q": [0.0, [0.1, 0.2]], "t": [0.0, 1.0]}, "reference.q[1]", "expected 3 values"),
    ({"kind": "waypoints", "q": [0.0, 0.1], "t": [0.5, 1.0]}, "reference.t[0]", "first time must be 0"),
    ({"kind": "waypoints", "q": [0.0, 0.1, 0.2], "t": [0.0, 1.0, 1.0]}, "reference.t[2]", "must increase"),
    ({"kind": "waypoints", "q": [0.0, 0.1], "t": [0.0, 1.0], "loop": True}, "reference.q", "must equal the first"),
])
def test_bad_shapes_raise_one_key_errors(table, key, match):
    with pytest.raises(ConfigValueError, match=match) as e:
        _ref(table, 3)
    assert e.value.key == key


def test_a_bad_table_is_a_one_line_scenario_error_naming_the_file(tmp_path):
    bad = _write(tmp_path, "bad.csv", "0,0,0\n1,0.1,0.2\n0.5,0.2,0.3\n")
    scn = scenario.load("two_link_table", [f'reference.file="{bad}"'])
    with pytest.raises(ScenarioError) as e:
        runner.run_scenario(scn, None)
    msg = str(e.value)
    assert "two_link_table.toml" in msg and "reference.file" in msg and "\n" not in msg


def test_check_reports_leaving_the_box_and_the_velocity_bound():
    ref = _ref(WAY, 3)
    assert ref.check(5.0, 0.0, 1.0, 1.0) == []
    problems = ref.check(5.0, [0.0, 0.0, 0.0], [0.4, 1.0, 1.0], [1.0, 0.2, 1.0])
    assert [k for k, _ in problems] == ["reference.q", "reference.q"]
    assert "y_d[0] leaves the position box" in problems[0][1] and "0.5" in problems[0][1]
    assert "y_d'[1] exceeds the velocity bound" in problems[1][1]
    # Only [0, t_end] counts: the second segment (to 0.5 on joint 0) starts at 1 s.
    assert ref.check(0.5, 0.0, 0.4, 1.0) == []
    # Every kind has it, the sinusoid too (the centre of the box matters).
    sine = Sinusoid([0.5], [1.0], [0.0], [1.0])
    assert sine.check(10.0, 1.0, 0.6, 0.6) == [] and len(sine.check(10.0, 0.0, 0.6, 0.6)) == 1
    np.testing.assert_allclose(sine.peak_acceleration(10.0), 0.5, rtol=1e-6)


@pytest.mark.parametrize("name", ["panda_multisine", "panda_pick_place", "two_link_table"])
def test_the_shipped_scenarios_of_each_kind_stay_in_their_box(name):
    from blf_mujoco import build

    res = scenario.resolve(scenario.load(name))
    setup = build.build(res)
    assert setup.reference.check(res.cfg.sim.t_end, res.q_center, res.b1, res.b2) == []


ENGINE_CASES = [
    ("two_link_sine", ["sim.t_end=1.2", "metrics.settle_time=0.5", "sim.timestep=0.001", "controller.k3=[3.0, 0.8]",
                       "reference=" + '{kind="multisine", offset=[-0.05, 0.08], amplitudes=[[0.2, 0.05], '
                       "[0.1, -0.02]], frequencies=[[1.0, 3.0]], phases=[[-1.5707963267948966, "
                       "-1.5707963267948966]]}"]),
    ("two_link_sine", ["sim.t_end=1.2", "metrics.settle_time=0.5", "sim.timestep=0.001", "controller.k3=[3.0, 0.8]",
                       'reference={kind="waypoints", q=[[-0.3, 0.0], [0.0, 0.2], [-0.3, 0.0]], '
                       "t=[0.0, 0.6, 1.0], loop=true}"]),
    ("two_link_table", ["sim.t_end=1.2", "metrics.settle_time=0.5", "sim.timestep=0.001", "controller.k3=[3.0, 0.8]"]),
]


@pytest.mark.parametrize("name,overrides", ENGINE_CASES, ids=["multisine", "waypoints", "table"])
def test_each_kind_runs_in_both_engines_bit_for_bit(name, overrides):
    runs = {}
    for engine in ("compiled", "python"):
        scn = scenario.load(name, overrides + [f'sim.engine="{engine}"'])
        runs[engine] = runner.run_scenario(scn, None)[1]
    assert runs["compiled"].metrics["engine"] == "compiled" and runs["python"].metrics["engine"] == "python"
    assert runs["compiled"].status == "ok", runs["compiled"].stop_reason
    assert_same_run(runs["compiled"], runs["python"])


# --------------------------------------------------------------------------- waypoints with ruckig
RUCKIG = ['reference={kind="waypoints", q=[0.0, 0.5, -0.3, 0.0], timing="ruckig", max_velocity=0.6, '
          'max_acceleration=1.0, max_jerk=5.0, dwell=0.5, loop=true}', "initial.q=0.0", "initial.qd=0.0"]


def test_ruckig_waypoints_are_time_optimal_within_their_limits_and_run_in_both_engines():
    pytest.importorskip("ruckig")
    from blf_mujoco import runner, scenario

    runs = {e: runner.run_scenario(scenario.load("paper_one_link_corrected", RUCKIG + [f'sim.engine="{e}"']),
                                   None)[1] for e in ("compiled", "python")}
    s = runs["compiled"].series
    assert runs["compiled"].status == "ok"
    assert np.abs(s["yd_dot"]).max() == pytest.approx(0.6, rel=1e-3)  # the velocity limit is reached, not passed
    assert np.abs(s["yd_ddot"]).max() == pytest.approx(1.0, rel=5e-3)
    assert s["yd"].min() == pytest.approx(-0.3, abs=1e-9) and s["yd"].max() == pytest.approx(0.5, abs=1e-9)
    for key in s:
        np.testing.assert_array_equal(s[key], runs["python"].series[key], err_msg=key)


@pytest.mark.parametrize("extra,key", [("t=[0.0, 1.0]", "reference.t"), ("", "reference.max_jerk")])
def test_ruckig_waypoints_errors_name_their_key(extra, key):
    pytest.importorskip("ruckig")
    from blf_mujoco import runner, scenario
    from blf_mujoco.errors import ScenarioError

    table = ('reference={kind="waypoints", q=[0.0, 0.5], timing="ruckig", max_velocity=0.6, max_acceleration=1.0'
             + (", max_jerk=5.0" if key != "reference.max_jerk" else "") + (", " + extra if extra else "") + "}")
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        runner.build(scenario.resolve(scenario.load("paper_one_link_corrected", [table, "initial.q=0.0", "initial.qd=0.0"])))


def test_a_table_or_a_ruckig_trajectory_beyond_the_memory_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    from blf_mujoco import references, resources

    t = np.linspace(0.0, 10.0, 2001)
    q = np.stack([0.1 * np.sin(t), 0.1 * np.cos(t)], axis=1)
    csv = tmp_path / "big.csv"
    np.savetxt(csv, np.column_stack([t, q]), delimiter=",")
    npz = tmp_path / "big.npz"
    np.savez_compressed(npz, t=t, q=q)
    table = Table(t, q)
    held = sum(v.nbytes for v in (table.t, table.q, table.coef, table._h))
    assert held <= references.spline_bytes(len(t), 2)  # the spline's own arrays, with its solve's
    spline = references.spline_bytes(len(t), 2)
    arrays = t.nbytes + q.nbytes
    assert 2 * arrays < spline < references.CSV_BYTES_PER_BYTE * csv.stat().st_size
    for file, limit, text in ((csv, 15 * csv.stat().st_size, "of text"),  # parsing the CSV
                              (npz, 2 * arrays - 1, "of arrays"),  # loading the NPZ (uncompressed)
                              (npz, spline - 1, "a spline through the 2001 rows")):  # then the spline
        monkeypatch.setattr(resources, "memory_limit", lambda limit=limit: limit)
        with pytest.raises(ConfigValueError, match=text) as e:
            _ref({"kind": "table", "file": str(file)}, 2)
        assert e.value.key == "reference.file" and "estimated" in e.value.message
    monkeypatch.setattr(resources, "memory_limit", lambda: 10**9)
    assert _ref({"kind": "table", "file": str(csv)}, 2).n == _ref({"kind": "table", "file": str(npz)}, 2).n == 2
    # ruckig: the samples of a segment are counted before it is sampled
    monkeypatch.setattr(resources, "memory_limit", lambda: 10**6)
    with pytest.raises(ConfigValueError, match="estimated") as e:
        _ref({"kind": "waypoints", "timing": "ruckig", "q": [0.0, 1.0, 0.0], "max_velocity": 0.01,
              "max_acceleration": 1.0, "max_jerk": 10.0}, 1)
    assert e.value.key == "reference.q[1]" and "samples every 2 ms" in e.value.message


# --------------------------------------------------------------- the box check: closed form, every segment
def _sampled(ref, t_end, q_center, b1, b2):
    """The old check: y_d sampled every 1 ms (what a segment shorter than that hid from)."""
    from blf_mujoco.references.checks import CHECK_DT, sampled_check

    return sampled_check(ref, t_end, q_center, b1, b2, CHECK_DT)


def test_a_waypoint_segment_shorter_than_the_sampling_step_is_checked_in_closed_form():
    """panda_pick_place with reference.t = [0, 0.0005, ...]: y_d' peaks at 1.875 x 0.5 / 0.0005 =
    1875 rad/s at t = 0.25 ms, between two 1 ms samples."""
    q = [[0.0], [0.5], [0.5], [0.0]]
    ref = _ref({"kind": "waypoints", "q": q, "t": [0.0, 0.0005, 3.0, 5.0]}, 1)
    assert _sampled(ref, 6.0, 0.0, 1.0, 2.0) == []  # what the samples saw
    (key, msg), = ref.check(6.0, 0.0, 1.0, 2.0)
    assert key == "reference.q" and "y_d'[0] exceeds the velocity bound" in msg
    assert "1875 > b2 = 2" in msg and "t = 0.00025 s" in msg
    # looped: a short segment late in the cycle counts once the horizon covers it, not before
    loop = _ref({"kind": "waypoints", "q": [[0.0], [0.5], [0.51], [0.0]], "t": [0.0, 2.0, 2.0004, 4.0],
                 "loop": True}, 1)
    assert loop.check(1.9, 0.0, 1.0, 2.0) == [] and _sampled(loop, 9.0, 0.0, 1.0, 2.0) == []
    for t_end in (2.0002, 3.0, 9.0):
        (_, msg), = loop.check(t_end, 0.0, 1.0, 2.0)
        assert "46.88 > b2" in msg and "at t = 2 s" in msg  # 1.875 x 0.01 / 0.0004 at 2.0002 s
    # a horizon that ends inside a segment: y_d there, and the peak of y_d' only if reached
    A, tA, Y, tY = ref.extremes(0.0002, 0.0)
    s = (0.0002 / 0.0005)
    np.testing.assert_allclose(A, 0.5 * s**3 * (10 - 15 * s + 6 * s * s))
    np.testing.assert_allclose(Y, 0.5 * 30 * s**2 * (1 - s) ** 2 / 0.0005)
    assert tA[0] == pytest.approx(0.0002) and tY[0] == pytest.approx(0.0002)


def test_the_pick_place_case_is_refused_before_the_run():
    from blf_mujoco import build

    scn = scenario.load("panda_pick_place", ["reference.t=[0.0, 0.0005, 3.0, 5.0, 6.0, 8.0]"])
    with pytest.raises(ScenarioError, match=r"reference\.q: y_d'\[0\] exceeds the velocity bound: "
                                            r"abs\(y_d'\) reaches 1875 > b2 = 2\.175 rad/s at t = 0\.00025 s"):
        build.build(scenario.resolve(scn))


def test_table_splines_are_checked_in_closed_form(tmp_path):
    # two knots 0.4 ms apart, off the 1 ms grid: y_d' peaks between two samples
    csv = _write(tmp_path, "spike.csv", "0,0\n1.0003,0\n1.0007,0.01\n2.5,0.01\n")
    ref = _ref({"kind": "table", "file": csv}, 1)
    A, tA, Y, tY = ref.extremes(3.0, 0.0)
    y, yd, _ = _eval(ref, np.linspace(0, 2.5, 2_500_001))
    assert A[0] == pytest.approx(np.abs(y).max(), rel=1e-6) and Y[0] == pytest.approx(np.abs(yd).max(), rel=1e-6)
    assert Y[0] > 25.0 and 1.0003 < tY[0] < 1.0007
    assert _sampled(ref, 3.0, 0.0, 100.0, 24.99) == []  # the samples see 24.98 rad/s
    (key, msg), = ref.check(3.0, 0.0, 100.0, 24.99)
    assert key == "reference.file" and "y_d'[0] exceeds the velocity bound: abs(y_d') reaches 25 > b2" in msg
    # only the part of the table inside the horizon counts
    assert ref.check(1.0, 0.0, 100.0, 24.99) == []
    # y_d'' is linear on each segment: its peak is exact too
    _, _, ydd = _eval(ref, np.linspace(0, 2.5, 2_500_001))
    assert ref.peak_acceleration(3.0)[0] == pytest.approx(np.abs(ydd).max(), rel=1e-3)


def test_cubic_range_is_the_exact_min_and_max():
    from blf_mujoco.references import cubic_range

    rng = np.random.default_rng(3)
    c = rng.normal(size=(4, 50, 2))
    h = rng.uniform(0.1, 3.0, (50, 1))
    lo, xlo, hi, xhi = cubic_range(*c, h)
    x = np.linspace(0, 1, 20001)[:, None, None] * h
    v = c[0] + x * (c[1] + x * (c[2] + x * c[3]))
    np.testing.assert_allclose(lo, v.min(0), atol=1e-7)
    np.testing.assert_allclose(hi, v.max(0), atol=1e-7)
    np.testing.assert_allclose(c[0] + xhi * (c[1] + xhi * (c[2] + xhi * c[3])), hi, atol=1e-12)
    assert (xlo >= 0).all() and (xhi <= h).all()


def test_a_sinusoid_is_exact_over_less_than_a_period():
    sine = Sinusoid([1.0], [1.0], [0.0], [0.0])  # y_d = sin t: over [0, 1] its max is sin 1
    assert sine.check(1.0, 0.0, 0.842, 2.0) == [] and len(sine.check(1.0, 0.0, 0.841, 2.0)) == 1
    assert sine.check(2.0, 0.0, 0.9999, 2.0) != []  # pi/2 is inside [0, 2]
    assert sine.extremes(4.0, 0.5)[0][0] == pytest.approx(0.5 - np.sin(4.0))  # sin 4 = -0.757: 3 pi / 2 > 4
    A, _, Y, _ = sine.extremes(5.0, 0.5)
    assert A[0] == pytest.approx(1.5) and Y[0] == pytest.approx(1.0)  # -1 at 3 pi / 2 < 5; cos 0 = 1
    np.testing.assert_allclose(sine.peak_acceleration(1.0), np.sin(1.0))


def test_a_multisine_cannot_hide_between_samples():
    """sin(1000 pi t) is 0 at every 1 ms sample; its amplitude 1 is still found."""
    ref = _ref({"kind": "multisine", "amplitudes": [1.0], "frequencies": [1000 * np.pi]}, 1)
    assert _sampled(ref, 1.0, 0.0, 0.5, 1e4) == []
    (key, msg), = ref.check(1.0, 0.0, 0.5, 1e4)
    assert key == "reference.amplitudes" and "y_d[0] leaves the position box" in msg
    assert ref.check(1.0, 0.0, 1.0, 1e4) == []  # the amplitude bound proves it
    # not provable by the amplitudes, inside by a hair: passes (refined between samples)
    two = Multisine([0.0], [[0.3, 0.2]], [[1.0, np.sqrt(2) * 50]], [[0.0, 0.0]])
    t = np.linspace(0.0, 3.0, 3_000_001)
    peak = np.abs(two._derivative(t, 0, 0)).max()
    assert peak < 0.5
    assert two.check(3.0, 0.0, peak * (1 + 1e-6), 100.0) == []
    assert len(two.check(3.0, 0.0, peak * (1 - 1e-6), 100.0)) == 1


def test_check_reports_exact_reference_bounds_for_short_segments():
    from blf_mujoco import feasibility

    way = ('reference={kind="waypoints", q=[[0.0, 0.0], [0.0001, 0.0], [0.2, 0.1], [0.0, 0.0]], '
           't=[0.0, 0.0005, 3.0, 6.0]}')
    scn = scenario.load("two_link_sine", [way, "initial.q=0.0", "initial.qd=0.0"])
    report = feasibility.check(scn, samples=200)
    assert report.Y[0] == pytest.approx(1.875 * 0.0001 / 0.0005)


def test_table_files_that_are_not_what_they_say_are_one_line_on_reference_file(tmp_path):
    npy = tmp_path / "a.npy"
    np.save(npy, np.zeros((3, 3)))
    renamed = tmp_path / "renamed.npz"
    renamed.write_bytes(npy.read_bytes())
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"t,q1,q2\n0,0,0\n")
    cplx = tmp_path / "complex.npz"
    np.savez(cplx, t=np.array([0.0, 1.0]), q=np.array([[0.0, 0.0], [0.1 + 1j, 0.2]]))
    text = tmp_path / "text.npz"
    np.savez(text, t=np.array(["0", "1"]), q=np.zeros((2, 2)))
    cases = [(renamed, "a single .npy array, not an .npz archive"), (junk, "is not an .npz archive"),
             (cplx, "array 'q' is complex (complex128): t and q must be real numbers"), (text, "not numbers"),
             (_write(tmp_path, "empty.csv", ""), "no data rows"),
             (_write(tmp_path, "header.csv", "t,q1,q2\n# nothing yet\n"), "no data rows"),
             (_write(tmp_path, "late.csv", "0.5,0,0\n1,0.1,0.2\n"), "the first time must be 0, got 0.5")]
    for file, match in cases:
        with pytest.raises(ConfigValueError) as e:
            _ref({"kind": "table", "file": str(file)}, 2)
        assert e.value.key == "reference.file" and match in e.value.message, e.value.message
        assert "np." not in e.value.message and "\n" not in e.value.message


def test_a_csv_table_may_start_with_a_byte_order_mark(tmp_path):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + TABLE.read_bytes())
    np.testing.assert_array_equal(load_table(str(bom), 2)[1], load_table(str(TABLE), 2)[1])
    headless = tmp_path / "bom-numbers.csv"
    headless.write_bytes(b"\xef\xbb\xbf0,0,0\n1,0.1,0.2\n")
    np.testing.assert_array_equal(load_table(str(headless), 2)[0], [0.0, 1.0])


def test_messages_show_numbers_not_numpy_scalars():
    with pytest.raises(ConfigValueError, match=r"^reference\.t\[0\]: the first time must be 0, got 0\.5$"):
        _ref({"kind": "waypoints", "q": [0.0, 0.1], "t": [0.5, 1.0]}, 1)
    with pytest.raises(ConfigValueError, match=r"times must increase: 1\.0 after 1\.0$"):
        _ref({"kind": "waypoints", "q": [0.0, 0.1, 0.2], "t": [0.0, 1.0, 1.0]}, 1)
    table = scenario.read_toml(scenario.locate("paper_one_link"), "x")
    table["controller"]["lambda2"] = np.float64(-0.5)
    table["sim"]["t_end"] = np.float64(1e300)
    with pytest.raises(ScenarioError, match=r"sim\.t_end: 1e\+300 is out of range"):
        scenario.load_table(table, None, "<dict>")
    table["sim"]["t_end"] = 60.0
    with pytest.raises(ScenarioError, match=r"controller\.lambda2: Input should be greater than 0 \(got -0\.5\)$"):
        scenario.load_table(table, None, "<dict>")


# --------------------------------------------------------------- what a builder is given
def test_the_reference_context_gives_the_scenarios_model_once_and_only_when_read(monkeypatch):
    """build.reference_context: n, the control period, initial.q (read-only) and the scenario's
    model, compiled on the first read and kept; a sinusoid never reads it (no compile)."""
    from blf_mujoco import arms, build

    res = scenario.resolve(scenario.load("two_link_sine"))
    compiled = []
    real = arms.compile_nominal
    monkeypatch.setattr(arms, "compile_nominal", lambda *a, **k: compiled.append(1) or real(*a, **k))
    ctx = build.reference_context(res)
    assert (ctx.n, ctx.dt) == (2, res.control_dt) and ctx.q0.tolist() == res.q0.tolist()
    with pytest.raises(ValueError, match="read-only"):
        ctx.q0[0] = 1.0
    ref = build_reference(res.reference, ctx)
    assert isinstance(ref, Sinusoid) and compiled == []
    assert ctx.model is ctx.model and ctx.model.nq == 2 and compiled == [1]
    given = real(res.build_spec())
    assert build.reference_context(res, given).model is given and compiled == [1]


def test_a_context_without_a_model_says_so_on_reference_kind():
    with pytest.raises(ConfigValueError, match="needs the scenario's model") as e:
        _ = ReferenceContext(2, 1e-3).model
    assert e.value.key == "reference.kind"
    with pytest.raises(TypeError, match="ReferenceContext"):
        build_reference(get_reference("setpoint").params(kind="setpoint", value=0.0), 2)


def test_no_module_of_the_references_package_is_over_600_lines():
    from pathlib import Path

    from blf_mujoco import references

    folder = Path(references.__file__).parent
    sizes = {p.name: len(p.read_text().splitlines()) for p in folder.glob("*.py")}
    assert {"__init__.py", "base.py", "checks.py", "analytic.py", "waypoints.py", "table.py", "cartesian.py"} <= set(sizes)
    assert max(sizes.values()) <= 600, sizes
