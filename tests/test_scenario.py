"""Scenario validation: every bad input is one line naming the file and key, exit 2, nothing written."""

import subprocess
import sys
import tomllib

import numpy as np
import pytest

from blf_mujoco import cli, runner, scenario
from blf_mujoco.errors import ScenarioError
from blf_mujoco.scenario import to_toml


@pytest.fixture
def paper(root):
    return root / "scenarios" / "paper_one_link.toml"


def _variant(tmp_path, paper, edit):
    table = tomllib.loads(paper.read_text())
    edit(table)
    p = tmp_path / "variant.toml"
    p.write_text(to_toml(table))
    return p


def _error(path, overrides=None) -> ScenarioError:
    with pytest.raises(ScenarioError) as exc:
        scn = scenario.load(path, overrides)
        runner.build(scenario.resolve(scn))
    return exc.value


CASES = [
    ("unknown top-level key", lambda t: t.update(extra={"a": 1}), "extra", "unknown key"),
    ("unknown nested key", lambda t: t["controller"].update(k4=1.0), "controller.k4", "unknown key"),
    ("typo in a sim key", lambda t: t["sim"].update(timestpe=0.001), "sim.timestpe", "unknown key"),
    ("unknown approximator key", lambda t: t["controller"]["approximator"].update(muu=1.0),
     "controller.approximator.muu", "unknown key"),
    ("non-positive gain", lambda t: t["controller"].update(k2=0.0), "controller.k2", "greater than 0"),
    ("negative per-joint entry", lambda t: t["controller"].update(lambda1=[-2.0]), "controller.lambda1[0]",
     "greater than 0"),
    ("wrong shape", lambda t: t["controller"].update(k1=[0.5, 0.5]), "controller.k1", "expected 1 values"),
    ("wrong type", lambda t: t["constraints"].update(b1="wide"), "constraints.b1", "expected a number"),
    ("bool is not a number", lambda t: t["controller"].update(lambda2=True), "controller.lambda2", "number"),
    ("missing key", lambda t: t["controller"].pop("k3"), "controller.k3", "missing"),
    ("unknown controller", lambda t: t["controller"].update(kind="lqr"), "controller.kind", "unknown controller"),
    ("unknown model", lambda t: t.update(model={"name": "two_headed"}), "model.name", "unknown model"),
    ("unknown reference kind", lambda t: t["reference"].update(kind="chirp"), "reference.kind", "unknown reference"),
    ("bad integrator", lambda t: t["sim"].update(integrator="RK4"), "sim.integrator", "Euler"),
    ("q(0) outside the box", lambda t: t["initial"].update(q=1.2), "initial.q", "outside the constraint box"),
    ("q'(0) outside the box", lambda t: t["initial"].update(qd=-1.5), "initial.qd", "outside the constraint box"),
    ("e1(0) outside k1", lambda t: t["initial"].update(q=-0.2), "initial", "e1(0)"),
    ("e2(0) outside k2", lambda t: t["initial"].update(qd=-0.5), "initial", "e2(0)"),
    ("paper13 layout on the wrong arm", lambda t: t["controller"]["approximator"].update(layout="explicit"),
     "controller.approximator.centers", "needs centers"),
    ("explicit centres of the wrong width",
     lambda t: t["controller"]["approximator"].update(layout="explicit", centers=[[0.0, 0.0, 0.0]]),
     "controller.approximator.centers", "rows of 2"),
    ("tau_zero with a small k3", lambda t: t["controller"].update(e3_init="tau_zero", k3=0.5),
     "controller.e3_init", "tau_r(0)"),
]


@pytest.mark.parametrize("label,edit,key,text", CASES, ids=[c[0] for c in CASES])
def test_invalid_scenarios_name_file_and_key(tmp_path, paper, label, edit, key, text):
    path = _variant(tmp_path, paper, edit)
    err = _error(path)
    assert err.key == key, str(err)
    assert text in err.message, str(err)
    assert str(path) in str(err)
    assert "\n" not in str(err)


def test_set_overrides_go_through_the_same_validation(paper):
    scn = scenario.load(paper, ["controller.k3=5", "sim.t_end=2.5", "scenario.name=short"])
    assert scn.controller.k3 == 5.0 and scn.cfg.sim.t_end == 2.5 and scn.cfg.scenario.name == "short"
    err = _error(paper, ["controller.k3=-5"])
    assert err.key == "controller.k3" and "--set" in str(err)
    err = _error(paper, ["controller.kk=1"])
    assert err.key == "controller.kk" and err.message == "unknown key"
    err = _error(paper, ["sim.t_end.x=1"])
    assert err.key == "sim.t_end"
    with pytest.raises(ScenarioError):
        scenario.load(paper, ["no_equals_sign"])


def test_broadcasting_and_resolved_roundtrip(tmp_path, paper):
    res = scenario.resolve(scenario.load(paper))
    assert res.controller.k1 == [0.5] and res.cfg.constraints.tau_d == [10.0]
    p = tmp_path / "resolved.toml"
    p.write_text(to_toml(res.to_dict()))
    again = scenario.resolve(scenario.load(p))
    assert again.to_dict() == res.to_dict()


def test_cli_bad_input_exit_2_one_line_nothing_written(tmp_path, paper):
    bad = _variant(tmp_path, paper, lambda t: t["controller"].update(k1=-1.0))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "blf_mujoco", "run", str(bad), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(bad) in lines[0] and "controller.k1" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("content,text", [("[scenario\nname=1", "invalid TOML"), (None, "cannot read")])
def test_unreadable_files(tmp_path, content, text):
    p = tmp_path / "s.toml"
    if content is not None:
        p.write_text(content)
    assert cli.main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
    with pytest.raises(ScenarioError, match=text):
        scenario.load(p)


@pytest.mark.parametrize("override,key", [
    ("sim.t_end=inf", "sim.t_end"),
    ("initial.q=nan", "initial.q"),
    ("reference.amplitude=nan", "reference.amplitude"),
    ("sim.timestep=1e-9", "sim.timestep"),
    ("controller.approximator.etaa=1", "controller.approximator.etaa"),
    ("controller.approximator.w_gen=0.5", "controller.approximator.w_gen"),  # not used by paper13
    ('disturbances=[{kind="step"}]', "disturbances[0].amplitude"),
])
def test_non_finite_huge_and_unused_values_are_errors(paper, override, key):
    err = _error(paper, [override])
    assert err.key == key, str(err)


def test_tracking_metrics_use_the_true_state_not_the_measured_one(root):
    scn = scenario.load(root / "scenarios" / "paper_one_link_corrected.toml",
                        ["sim.t_end=6", "sensor.q_noise=0.01", "metrics.settle_time=3"])
    res, r = runner.run_scenario(scn, None)
    s, m = r.series, r.metrics
    true_rms = float(np.sqrt(np.mean((s["q"] - s["yd"])[s["t"] > 3] ** 2)))
    meas_rms = float(np.sqrt(np.mean(s["e1"][s["t"] > 3] ** 2)))
    assert np.isclose(m["rms_e1_settled"][0], true_rms) and meas_rms > 1.5 * true_rms


# ------------------------------------------------------------------ seeds of any size, memory
def test_the_seed_takes_any_integer_gymnasium_takes_and_only_the_seed(tmp_path, paper):
    from blf_mujoco.schema import any_int_keys

    assert any_int_keys(scenario.ScenarioCfg) == {"scenario.seed"}
    for seed in (2**63, 2**64, 2**160):
        scn = scenario.load(paper, [f"scenario.seed={seed}"])
        assert scn.cfg.scenario.seed == seed
        path = tmp_path / "resolved.toml"
        path.write_text(to_toml(scenario.resolve(scn).to_dict()))
        assert scenario.load(path).cfg.scenario.seed == seed  # the written scenario reruns the run
    for bad, text in (("-1", "greater than or equal to 0"), ("1.5", "integer")):
        with pytest.raises(ScenarioError, match=text):
            scenario.load(paper, [f"scenario.seed={bad}"])
    for key in ("output.record_every", "sim.control_decimation", "sensor.actuation_delay"):
        with pytest.raises(ScenarioError, match=r"2\*\*63") as exc:
            scenario.load(paper, [f"{key}={2**64}"])
        assert exc.value.key == key


def test_the_actuation_delay_ring_is_checked_against_the_memory_limit(paper, monkeypatch):
    from blf_mujoco import resources

    assert resources.memory_limit() > 0  # Linux: half of MemAvailable
    monkeypatch.setattr(resources, "memory_limit", lambda: 100_000)  # bytes
    scenario.resolve(scenario.load(paper, ["sensor.actuation_delay=1000"]))  # 1001 rows x 1 joint: 8 kB
    with pytest.raises(ScenarioError) as exc:
        scenario.resolve(scenario.load(paper, ["sensor.actuation_delay=20000"]))  # 160 kB
    assert exc.value.key == "sensor.actuation_delay"
    assert "estimated 160 kB" in exc.value.message and "limit of 100 kB" in exc.value.message
