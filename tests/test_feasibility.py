"""``blf-mujoco check``: condition (35) on the paper's example (docs/errata.md#e6) and on variants where it holds."""

import math

import numpy as np
import pytest
from conftest import arm4_urdf

from blf_mujoco import cli, feasibility, scenario


def _check(root, name="paper_one_link", overrides=(), **kw):
    return feasibility.check(scenario.load(root / "scenarios" / f"{name}.toml", list(overrides)), **kw)


def _cond(reading, constraint, joint=0):
    return [c for c in reading.conditions if c.constraint == constraint][joint]


@pytest.fixture(scope="module")
def paper():
    from conftest import ROOT

    return _check(ROOT)


def test_paper_example_as_written_errata_6(paper):
    q, qd, tau = (_cond(paper.literal, c) for c in ("q", "qd", "tau"))
    assert paper.A == [0.5] and paper.Y == [pytest.approx(0.1)]
    # b1 = 1 >= k1 + A = 0.5 + 0.5: holds with no margin.
    assert q.required == pytest.approx(1.0) and q.margin == pytest.approx(0.0, abs=1e-12) and q.verdict == "holds"
    # b2 = 1 < k2 + A1 = 0.6 + (0.1 + 2 * 0.5) = 1.7
    assert paper.literal.A1 == [pytest.approx(1.1)]
    assert qd.required == pytest.approx(1.7) and qd.margin == pytest.approx(-0.7) and qd.verdict == "fails"
    # A_r is infinite on |e2| <= k2: vacuous.
    assert math.isinf(paper.literal.Ar[0]) and tau.verdict == "vacuous" and "docs/errata.md#e6" in tau.note


def test_paper_example_over_the_sublevel_set_of_V0(paper):
    # e1(0) = 0.2 - 0.5 = -0.3, e2(0) = 0.2 - (0 - 2 (-0.3)) = -0.4, e3(0) = 0
    assert paper.e0["e1"] == [pytest.approx(-0.3)] and paper.e0["e2"] == [pytest.approx(-0.4)]
    assert paper.V3_0 == pytest.approx(0.5 * math.log(0.25 / 0.16) + 0.5 * math.log(0.36 / 0.20))
    assert paper.nn_term_0 == pytest.approx(13 * 3 * 0.25 / 200)  # N (2n+1) n c_theta^2 / (2 eta)
    assert paper.c_half == pytest.approx(2 * 13 * 3 * 0.25 / 100)
    # eps >= sup abs(f) - sup abs(f_hat) = 5.9 - 0.5 (1 + sqrt(2) 1.5) = 4.34 (f = -q' - 4.9 cos q, max at q = 0,
    # q' = +-1): V_bar = c/2 + eps^2/(4 lambda) > V(0)
    eps = 5.9 - 0.5 * (1 + math.sqrt(2) * 1.5)
    assert paper.epsilon_lower == pytest.approx(eps, rel=1e-9) and paper.epsilon == paper.epsilon_lower >= 4.3
    assert paper.sup_f == [pytest.approx(5.9)] and paper.epsilon_declared == 0.0
    V_bar = paper.c_half + eps**2 / (4 * 2.0)
    assert V_bar > paper.V3_0 + paper.nn_term_0
    assert paper.V_bar == pytest.approx(V_bar) and paper.rho == pytest.approx(math.sqrt(1 - math.exp(-2 * V_bar)))
    e1m, e2m = 0.5 * paper.rho, 0.6 * paper.rho
    q, qd, tau = (_cond(paper.sublevel, c) for c in ("q", "qd", "tau"))
    assert q.required == pytest.approx(e1m + 0.5) and q.verdict == "holds"
    assert qd.required == pytest.approx(e2m + 0.1 + 2 * e1m) and qd.verdict == "fails"
    # A_r against the exact max: M = 1, |f_hat| <= c_theta (1 + sqrt(2) mu); the max over e2, y_d'' is at a
    # corner, over e1 found on a fine 1-D grid.
    e1 = np.linspace(-e1m, e1m, 400001)
    e2, g2 = -e2m, 0.36 - e2m**2
    u = -5 * e2 - 0.5 * e2 / g2 + 0.02 - 2 * e2 + 4 * e1 - g2 * e1 / (0.25 - e1**2)
    exact = np.abs(u).max() + 0.5 * (1 + math.sqrt(2) * 1.5)
    assert paper.sublevel.Ar[0] == pytest.approx(exact, rel=1e-6)
    assert paper.sublevel.Ar_upper[0] >= exact
    assert tau.required == pytest.approx(9 * paper.rho + exact, rel=1e-6) and tau.verdict == "fails"
    assert paper.omega == pytest.approx(9.0 / 0.6)  # (k3 / k2) / M for one joint with M = 1
    assert not paper.sublevel.holds() and not paper.literal.holds()


def test_the_eps_bound_is_the_larger_of_declared_and_lower_bound(root):
    big = _check(root, epsilon=6.0, samples=300)
    assert big.epsilon == 6.0 and big.epsilon_lower == pytest.approx(4.339, abs=1e-3)
    small = _check(root, epsilon=1.0, samples=300)
    assert small.epsilon == small.epsilon_lower and small.epsilon_declared == 1.0
    # a projection box that can represent f: no lower bound
    wide = _check(root, overrides=["controller.approximator.c_theta=3.0"], samples=300)
    assert wide.epsilon_lower == 0.0 and wide.epsilon_joint == [0.0]


def test_sampled_data_gain_over_the_sublevel_set_matches_the_closed_form(paper):
    from blf_mujoco.feasibility import bounds

    # the brief's figure: xi' at e2 = 0.7 is 32 x its value at 0 (k2 = 0.8)
    k2 = np.array([0.8])
    assert (bounds.xi_gain(np.array([0.7]), k2) / bounds.xi_gain(np.array([0.0]), k2))[0] == pytest.approx(32.14, rel=1e-3)
    # one joint, M = 1: omega = k3 sqrt(xi'(rho k2)) at e3 = 0, the worst point of the sub-level set
    e2 = 0.6 * paper.rho
    omega = 9.0 * math.sqrt((0.36 + e2**2) / (0.36 - e2**2) ** 2)
    assert paper.omega_sub == pytest.approx(omega, rel=1e-9) and paper.omega_sub_e2 == [pytest.approx(e2)]
    assert paper.xi_gain_ratio == pytest.approx((0.36 + e2**2) / (0.36 - e2**2) ** 2 * 0.36)
    e1 = 0.5 * paper.rho
    assert paper.omega12_sub == pytest.approx(math.sqrt(0.36 * (0.25 + e1**2) / (0.25 - e1**2) ** 2))
    assert paper.e2_rate_sub == pytest.approx(5.0 + 0.5 * (0.36 + e2**2) / (0.36 - e2**2) ** 2)
    sampled = {c.condition.split(" <=")[0]: c for c in paper.sampled}
    assert sampled["omega_23 dt"].required == pytest.approx(omega * 1e-3) and sampled["omega_23 dt"].verdict == "fails"
    assert paper.omega_dt == pytest.approx(0.015)  # at e = 0, as before: 15 rad/s x 1 ms
    assert paper.verdict() == "fails" and not paper.holds()


def test_suggestions_name_the_fixes_and_they_work(root, paper):
    text = "\n".join(paper.suggestions)
    assert "b2 >= k2 + A1 = 1.7" in text and "lambda1 <= (b2 - k2 - Y)/k1 = 0.6" in text
    fixed = _check(root, overrides=["controller.lambda1=0.6"], samples=500)
    assert _cond(fixed.literal, "qd").verdict == "holds"
    wider = _check(root, overrides=["constraints.b2=1.7"], samples=500)
    assert _cond(wider.literal, "qd").margin == pytest.approx(0.0, abs=1e-12)


def test_the_guarantee_can_hold_over_the_sublevel_set(root):
    # f = -q' - 4.9 cos q (up to 6.9 on b2 = 2) is within the box of c_theta = 2.5 (abs(f_hat) <= 7.8): eps >= 0 only; V(0) small
    # (start on y_d), the sub-level set small enough for the sampled-data gains at 1 kHz.
    r = _check(root, overrides=["constraints.b2=2.0", "constraints.tau_d=30", "controller.approximator.c_theta=2.5",
                                "controller.approximator.eta=1e7", "initial.q=0.5", "initial.qd=0.0"], samples=1000)
    assert r.epsilon_lower == 0.0
    assert r.sublevel.holds() and not r.literal.holds() and r.holds() and r.verdict() == "holds"
    assert _cond(r.literal, "tau").verdict == "vacuous"
    assert "guarantee holds" in r.one_line()


def test_large_nn_terms_or_unbounded_nets_make_reading_b_vacuous(root):
    cor = _check(root, "paper_one_link_corrected", samples=500)  # c_theta = 10: c/2 = 78
    assert cor.c_half == pytest.approx(78.0) and cor.rho == 1.0
    assert _cond(cor.sublevel, "tau").verdict == "vacuous"
    rbf = _check(root, overrides=['controller.approximator={kind="rbf",grid_points=3}'], samples=500)
    assert math.isinf(rbf.V_bar) and _cond(rbf.sublevel, "tau").verdict == "vacuous"
    rbf_p = _check(root, overrides=['controller.approximator={kind="rbf",grid_points=3,c_w=0.5}'], samples=500)
    assert rbf_p.nn_term_0 == pytest.approx(9 * 0.25 / 200) and math.isfinite(rbf_p.sublevel.Ar[0])


def test_no_nn_uses_sup_f_as_epsilon(root):
    r = _check(root, overrides=['controller.approximator={kind="none"}'], samples=2000)
    # f = -q' - 4.9 cos q on |q| <= 1, |q'| <= 1: sup |f| = 5.9 at (0, 1) (a face centre of D)
    assert r.epsilon == pytest.approx(5.9)
    assert r.V_bar == pytest.approx(r.epsilon**2 / (4 * 2.0))


def test_two_link_and_non_blf(root):
    r = _check(root, "two_link_sine", samples=500)
    assert len(r.literal.conditions) == 6 and r.joint_names == ["joint1", "joint2"]
    assert _cond(r.literal, "qd", 0).required == pytest.approx(0.8 + 0.5 + 2 * 0.2)
    assert 0 < r.omega_dt < feasibility.OMEGA_DT_WARN
    pd = _check(root, overrides=['controller={kind="pd",kp=10.0}'])
    assert not pd.applicable and "not applicable" in pd.one_line()


def test_run_prints_the_verdict_first_unless_quiet(root, tmp_path, capsys):
    args = ["run", str(root / "scenarios" / "paper_one_link.toml"), "--out", str(tmp_path / "r"),
            "--set", "sim.t_end=0.5", "--set", "metrics.settle_time=0.2"]
    assert cli.main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("feasibility (35): as written: q holds, q' fails, tau vacuous")
    assert "(eps = 4.34)" in first and "sampled data fails" in first
    assert cli.main(args + ["--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_check_command_writes_json(root, tmp_path, capsys):
    import json

    p = tmp_path / "c.json"
    assert cli.main(["check", str(root / "scenarios" / "paper_one_link.toml"), "--samples", "300",
                     "--json", str(p)]) == 0
    out = capsys.readouterr().out
    assert "(a) As written" in out and "(b) Over the sub-level set" in out and "Verdict:" in out
    d = json.loads(p.read_text())
    assert d["literal"]["conditions"][1]["required"] == pytest.approx(1.7)
    assert d["literal"]["Ar"] == [None]  # inf in JSON
    assert d["epsilon_lower"] >= 4.3 and d["epsilon_declared"] == 0.0 and d["verdict"] == "fails"
    assert [c["constraint"] for c in d["sampled"]] == ["dt"] * 3


def test_samples_are_bounded_by_a_limit_and_by_the_memory_they_take(root, monkeypatch, capsys):
    from blf_mujoco import resources
    from blf_mujoco.errors import ScenarioError

    path = str(root / "scenarios" / "paper_one_link.toml")
    assert cli.main(["check", path, "--samples", str(feasibility.MAX_SAMPLES + 1)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: --samples: at most {feasibility.MAX_SAMPLES}" in err
    monkeypatch.setattr(resources, "memory_limit", lambda: 10**6)  # bytes: 3125 samples of one joint
    with pytest.raises(ScenarioError, match="4000 samples on a 1-joint arm would take an estimated 1.28 MB") as e:
        _check(root)  # the default samples
    assert e.value.key == "--samples"
    assert _check(root, samples=3000).samples == 3000


def test_a_heavier_last_link_gets_a_hint_naming_tau_d(tmp_path, capsys):
    """A 4-joint URDF arm from ``init``, its last link then made 10x heavier (0.3 -> 3 kg): the reference
    needs more torque than tau_d at the last joint (the run breaks down at 1.5 s), and check says so."""
    arm = tmp_path / "arm4.urdf"
    arm.write_text(arm4_urdf(0.3))
    assert cli.main(["init", str(arm)]) == 0
    path = tmp_path / "arm4_starter.toml"
    path.write_text(capsys.readouterr().out)
    light = feasibility.check(scenario.load(path), samples=200)
    assert not any("the reference needs" in h for h in light.hints)
    arm.write_text(arm4_urdf(3.0))  # the user's change: the scenario names the file, so the nominal model follows
    heavy = feasibility.check(scenario.load(path), samples=200)
    hint = [h for h in heavy.hints if h.startswith("j4: the reference needs")]
    assert len(hint) == 1 and "above tau_d = 2.5" in hint[0] and "raise tau_d" in hint[0]
    assert heavy.tau_ref[3] == pytest.approx(2.95, abs=0.05) and heavy.hints[0] == hint[0]
    assert hint[0] in heavy.one_line() and "Hints (what is tight" in heavy.text()
