"""``blf-mujoco tune`` (blf_mujoco/tuning/): the score, the declared spaces, a study that resumes to
the same result, the tuned table usable by compare and suites, init --tune on a heavier arm."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from conftest import arm4_urdf

from blf_mujoco import benchmark, cli, controllers, runner, scenario
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.schema import Tunable
from blf_mujoco.tuning import TUNING_SEED_BASE, Tuner, apply, parse_range, score, space_for
from blf_mujoco.tuning.study import FAIL_PENALTY, NO_RUN_PENALTY, TRACK_CAP

#: A short deterministic scenario: the paper's arm for 1 s.
SHORT = ["sim.t_end=1.0", "metrics.settle_time=0.3"]


# ------------------------------------------------------------------------------------ the maths
def test_any_failure_outweighs_any_tracking_and_a_run_that_did_not_run_outweighs_both():
    ok = score({"status": "ok", "failed": "False", "rms_e1_normalised": "0.5"})
    worst_ok = score({"status": "ok", "failed": "False", "rms_e1_normalised": "1e9"})
    bad = score({"status": "violated", "failed": "True", "rms_e1_normalised": "0.001"})
    none = score({"status": "outside_domain"})
    assert ok == (0.5, False) and worst_ok == (TRACK_CAP, False)
    assert bad == (FAIL_PENALTY + 0.001, True) and bad[0] > worst_ok[0]
    assert none == (NO_RUN_PENALTY, True) and none[0] > FAIL_PENALTY + TRACK_CAP
    assert score({"status": "ok", "failed": "False", "rms_e1_settled": "0.02"})[0] == 0.02  # no moving joint


def _built_in() -> list[str]:
    """The controller kinds of this package (a test may have registered a plugin's)."""
    from blf_mujoco.controllers.base import CONTROLLERS

    return [k for k, o in CONTROLLERS.origins().items() if o == "built in"]


def test_every_controller_with_gains_declares_a_space_and_each_is_a_field_of_its_model():
    for kind in _built_in():
        params = controllers.get_controller(kind).params
        assert params.TUNABLE, kind
        for name, t in params.TUNABLE.items():
            assert name in params.model_fields and isinstance(t, Tunable), (kind, name)
            assert 0 < t.low < t.high


def test_a_relative_gain_keeps_the_per_joint_ratios_and_an_absolute_one_is_the_value():
    table = {"kind": "blf", "lambda1": [2.0, 4.0], "lambda2": 5.0, "lambda3": 7.0, "k1": 0.2, "k2": 0.8,
             "k3": [10.0, 3.0]}
    space = space_for(table, {"lambda2": Tunable(1.0, 50.0)})
    got = apply(table, space, {"lambda1": 2.0, "lambda2": 12.5, "lambda3": 0.5, "k3": 0.25})
    assert got["lambda1"] == [4.0, 8.0] and got["lambda2"] == 12.5 and got["lambda3"] == 3.5
    assert got["k3"] == [2.5, 0.75] and table["k3"] == [10.0, 3.0]  # the base is not touched


@pytest.mark.parametrize("text, message", [
    ("kp", "expected NAME=LOW:HIGH"), ("kp=1", "expected NAME=LOW:HIGH"), ("kp=a:2", "must be numbers"),
    ("kp=2:1", "low < high"), ("kp=0:1", "0 < low"), ("kp=1:2:cubic", "flags are"), ("kp=1:nan", "finite"),
])
def test_a_bad_range_is_one_line(text, message):
    with pytest.raises(ConfigValueError, match=message) as e:
        parse_range(text)
    assert e.value.key == "--range"


def test_a_range_of_no_parameter_is_refused_naming_the_parameters():
    with pytest.raises(ConfigValueError, match="'kq' is not a parameter of controller 'ctc'.*kp, kd"):
        space_for({"kind": "ctc", "kp": 25.0}, {"kq": Tunable(1.0, 2.0)})


# ------------------------------------------------------------------------------------ a study
def _trials(out: Path) -> list[dict]:
    with open(out / "trials.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """ctc on the paper's arm, 1 s: 2 trials, then resumed to 4; and 4 at once elsewhere."""
    root = tmp_path_factory.mktemp("tune")
    t = Tuner("paper_one_link", "ctc", 2, overrides=SHORT)
    first = t.run(root / "a", workers=1, progress=False)
    resumed = Tuner("paper_one_link", "ctc", 4, overrides=SHORT).run(root / "a", workers=2, progress=False)
    fresh = Tuner("paper_one_link", "ctc", 4, overrides=SHORT).run(root / "b", workers=1, progress=False)
    return root, first, resumed, fresh


def test_a_resumed_study_gives_what_one_run_gives_whatever_the_workers(study):
    root, first, resumed, fresh = study
    a, b = _trials(root / "a"), _trials(root / "b")
    assert [r["trial"] for r in a] == ["default", "0", "1", "2", "3"] and a == b
    assert _trials(root / "a")[:3] == a[:3] and first["trials"] == 2 and resumed["trials"] == 4
    assert (root / "a" / "tuned.toml").read_text() == (root / "b" / "tuned.toml").read_text()
    assert resumed["table"] == fresh["table"]


def test_the_study_runs_the_default_first_and_never_keeps_worse_than_it(study):
    root, _, s, _ = study
    values = [float(r["value"]) for r in _trials(root / "a")]
    assert s["best"]["value"] == min(values) <= values[0] == s["default"]["value"]
    assert s["seeds"] == [TUNING_SEED_BASE]  # a deterministic scenario: one run per set of gains
    rows = list(csv.DictReader(open(root / "a" / "results.csv", newline="")))
    assert len(rows) == 5 and {r["seed"] for r in rows} == {str(TUNING_SEED_BASE)}


def test_the_tuned_table_runs_in_compare_as_written(study, tmp_path):
    root, _, s, _ = study
    text = (root / "a" / "tuned.toml").read_text()
    assert text.startswith("# Tuned by blf-mujoco tune") and "[compare.ctc_tuned]" in text
    base = (Path(scenario.locate("paper_one_link"))).read_text()
    path = tmp_path / "with_tuned.toml"
    path.write_text(base + "\n" + text)
    scn = scenario.load(path, SHORT)
    assert scn.cfg.compare["ctc_tuned"] == s["table"]
    table = s["table"]
    assert table["kind"] == "ctc" and set(table) == {"kind", "kp", "kd"}


def test_a_study_of_another_scenario_is_refused_not_mixed_in(study, capsys):
    root, *_ = study
    code = cli.main(["tune", "paper_one_link", "--controller", "ctc", "--trials", "4", "--set", "sim.t_end=1.1",
                     "--set", "metrics.settle_time=0.3", "--out", str(root / "a"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "holds a study of another scenario" in err and "Traceback" not in err
    summary = json.loads((root / "a" / "summary.json").read_text())
    assert summary["trials"] == 4  # untouched


@pytest.mark.parametrize("argv, key", [
    (["--controller", "no_such"], "--controllers"),
    (["--controller", "ctc", "--trials", "0"], "--trials"),
    (["--controller", "ctc", "--range", "kp=5:1"], "--range"),
    (["--controller", "ctc", "--range", "kq=1:5"], "--range"),
    (["--controller", "ctc", "--name", "../x"], "--name"),
])
def test_bad_tune_arguments_are_one_line_and_write_nothing(argv, key, tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["tune", "paper_one_link", *argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and not out.exists()


def test_a_folder_of_yours_is_refused_and_left_as_it_was(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "results.csv").write_text("my data\n")
    assert cli.main(["tune", "paper_one_link", "--controller", "ctc", "--trials", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "which this tool did not write" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["results.csv"] and (out / "results.csv").read_text() == "my data\n"


# ------------------------------------------------------------------------------------ suites
def test_a_suite_takes_a_table_per_arm_and_refuses_one_of_no_arm(tmp_path):
    suite = tmp_path / "s.toml"
    suite.write_text('''[benchmark]
name = "s"
arms = ["paper_one_link"]
controllers = ["ctc", "ctc_tuned"]
set = ["sim.t_end=0.5", "metrics.settle_time=0.1"]
[benchmark.conditions.nominal]
set = []
[benchmark.arm_compare.paper_one_link.ctc_tuned]
kind = "ctc"
kp = 400.0
kd = 40.0
''')
    cfg, path, arms = benchmark.load(suite)
    cells = benchmark.runs.plan_cells(cfg, str(path), arms)
    scn = benchmark.runs._compose(cfg, cells[0], 0, "ctc_tuned")
    assert scn.cfg.controller["kp"] == 400.0
    suite.write_text(suite.read_text().replace("arm_compare.paper_one_link", "arm_compare.two_link_sine"))
    with pytest.raises(ScenarioError, match="not one of benchmark.arms") as e:
        benchmark.load(suite)
    assert e.value.key == "benchmark.arm_compare.two_link_sine"


def test_a_suite_never_evaluates_on_tuning_seeds(tmp_path):
    suite = tmp_path / "s.toml"
    suite.write_text(f'''[benchmark]
name = "s"
arms = ["paper_one_link"]
controllers = ["ctc"]
seeds = {TUNING_SEED_BASE + 1}
[benchmark.conditions.nominal]
set = []
''')
    with pytest.raises(ScenarioError) as e:
        benchmark.load(suite)
    assert e.value.key == "benchmark.seeds"


# ------------------------------------------------------------------------------------ init --tune
def test_init_tune_on_the_heavier_arm_writes_gains_that_keep_every_constraint(tmp_path, capsys):
    """The issue's case: the last link 0.3 -> 3 kg. init now asks of the reference at most 70 % of
    tau_d (the heavier link's gravity alone needs more than tau_d at 1.5 s of the lighter arm's
    reference), and --tune then searches the BLF gains on the starter's own run."""
    arm = tmp_path / "arm4.urdf"
    arm.write_text(arm4_urdf(3.0))
    out = tmp_path / "arm4.toml"
    code = cli.main(["init", str(arm), "--tune", "4", "--out", str(out), "--tune-out", str(tmp_path / "study"),
                     "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "init_tuned:" in err and "passes every tuning run" in err
    text = out.read_text()
    assert "# gains tuned by `blf-mujoco init --tune 4`" in text and "lambda1 = " in text
    assert "amplitude is scaled down" in text
    _, r = runner.run_scenario(scenario.load(out), None)
    m = r.metrics
    assert r.status == "ok" and m["steps"] == m["steps_planned"]
    assert all(sum(v) == 0 for v in m["violations"].values()), m["violations"]


def test_docs_tuning_lists_every_declared_space():
    from blf_mujoco.tuning.space import Gain

    page = (Path(__file__).resolve().parents[1] / "docs" / "tuning.md").read_text()
    for kind in _built_in():
        p = controllers.get_controller(kind).params
        row = f"| `{kind}` | " + "; ".join(Gain(n, t).describe() for n, t in p.TUNABLE.items()) + " |"
        assert row in page, row
