"""blf_mujoco.benchmark: the quick suite runs every cell with paired draws, one horizon, failure
kinds apart and intervals; a rerun resumes; a suite names any controller; a bad suite is one line."""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import pytest

from blf_mujoco import benchmark, binding, scenario, stats
from blf_mujoco.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "quick"
    docs = out.parent / "docs" / "benchmark.md"
    s = benchmark.run_benchmark("quick", out, workers=2, progress=False, command="blf-mujoco benchmark quick",
                                docs=docs)
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return s, out, docs, rows


def test_quick_suite_runs_every_cell_once_per_seed_of_a_random_condition(quick):
    s, out, _, rows = quick
    cfg, _, arms = benchmark.load("quick")
    by_cond = {c["condition"]: c for c in s["conditions"]}
    assert by_cond["nominal"]["random"] is False and by_cond["nominal"]["seeds"] == 1  # deterministic: once
    assert by_cond["random_init"]["random"] is True and by_cond["random_init"]["seeds"] == cfg.seeds
    n = sum(c["seeds"] for c in s["conditions"]) * len(cfg.controllers)
    assert s["runs"] == n == len(rows) and s["ran"] == n and s["resumed"] == 0
    assert {r["controller"] for r in rows} == set(cfg.controllers)
    for r in rows:  # the label of every run
        assert r["arm"] in arms and r["condition"] in cfg.conditions and r["seed"].isdigit()
    for name in ("results.csv", "cells.csv", "summary.json", "benchmark.md", "figures/failure_rates.png",
                 "figures/margins.png"):
        assert (out / name).is_file(), name


def test_draws_are_paired_and_every_run_has_one_horizon(quick):
    _, _, _, rows = quick
    starts = defaultdict(set)
    for r in rows:
        assert r["status"] in ("ok", "violated", "breakdown", "diverged", "rejected", "outside_domain"), r["status"]
        if r["status"] != "outside_domain":
            starts[(r["arm"], r["condition"], r["seed"])].add((r["q0"], r["qd0"]))
            assert float(r["t_end"]) == pytest.approx(1.5, abs=1e-3)  # scored to t_end, whatever happened
    assert all(len(v) == 1 for v in starts.values())  # one initial state per (arm, condition, seed)
    random_starts = {k[2]: v for k, v in starts.items() if k[1] == "random_init" and k[0] == "paper_one_link"}
    assert len({next(iter(v)) for v in random_starts.values()}) == len(random_starts)  # seeds differ


def test_cells_have_intervals_and_paired_tests(quick):
    s, _, _, _ = quick
    cells = {(c["condition"], c["arm"], c["controller"]): c for c in s["cells"]}
    cfg, _, _ = benchmark.load("quick")
    for (_cond, arm, ctrl), c in cells.items():
        if arm == "all":
            continue
        assert c["valid"] + c["outside_domain"] + c["invalid"] + c["errors"] == c["runs"]
        k, n = c["failed"], c["valid"]
        assert (c["failure_rate"], c["failure_low"], c["failure_high"]) == pytest.approx(stats.rate(k, n))
        assert 0 <= c["failure_low"] <= c["failure_rate"] <= c["failure_high"] <= 1
        assert c["failed"] == sum(c[s_] for s_ in ("violated", "breakdown", "diverged", "rejected", "error"))
        assert c["rms_e1_low"] <= c["rms_e1_median"] <= c["rms_e1_high"]
        assert math.isfinite(c["rms_e1_cvar50"]) and c["rms_e1_cvar50"] >= c["rms_e1_median"] - 1e-12
        if ctrl != cfg.reference:
            assert c["pairs"] == n  # every seed paired with the reference's
    pooled = cells[("random_init", "all", "pd")]
    assert pooled["valid"] == sum(cells[("random_init", a, "pd")]["valid"] for a in cfg.arms)
    assert "rms_e1_median" not in pooled  # raw tracking errors are never pooled across arms


def test_markdown_page_and_docs_copy(quick):
    _, out, docs, _ = quick
    page = docs.read_text()
    for word in ("MuJoCo", "NumPy", "SciPy", "## Failures per arm", "### `paper_one_link`", "## Condition `nominal`",
                 "deterministic: one run per controller", "4 seeds (random)", "Clopper-Pearson", "Holm",
                 "Constraint activity", "## Significant differences", "benchmark_figures/failure_rates.png"):
        assert word in page, word
    assert (docs.parent / "benchmark_figures" / "failure_rates.png").is_file()
    assert "](figures/failure_rates.png)" in (out / "benchmark.md").read_text()


def test_rerun_resumes_everything(quick):
    s, out, _, _ = quick
    again = benchmark.run_benchmark("quick", out, workers=2, progress=False)
    assert again["ran"] == 0 and again["resumed"] == s["runs"]
    assert json.dumps(again["cells"], sort_keys=True) == json.dumps(s["cells"], sort_keys=True)


def test_scenario_toml_reruns(quick):
    _, out, _, _ = quick
    run = next(p for p in (out / "runs").iterdir() if p.is_dir())
    res = scenario.resolve(scenario.load(run / "scenario.toml"))
    params = json.loads((run / "params.json").read_text())
    assert res.cfg.scenario.seed == params["label"]["seed"] and res.cfg.sim.on_breakdown == "continue"


def test_a_suite_names_a_plugin_controller_by_kind_or_table(tmp_path):
    """The example suite of docs/benchmark.md: a plugin's controller beside the presets."""
    from blf_mujoco import plugins

    plugins.load_plugin(str(ROOT / "examples" / "my_controller.py"))
    s = benchmark.run_benchmark(ROOT / "examples" / "my_suite.toml", tmp_path / "b", workers=2, progress=False)
    ctrls = {c["controller"] for c in s["cells"]}
    assert {"sat_pd", "blf_lwnn", "ctc"} <= ctrls
    sat = [c for c in s["cells"] if c["controller"] == "sat_pd" and c["arm"] != "all"]
    assert sat and all(c["valid"] >= 1 for c in sat)


def test_binding_brings_the_reference_to_its_bound():
    res = scenario.resolve(scenario.load("paper_one_link", ["sim.t_end=20"]))
    for kind, level, key in (("position", 0.97, "q"), ("speed", 0.97, "qd"), ("torque", 1.0, "tau"),
                             ("infeasible", 1.1, "q")):
        ov = binding.bind(res, kind, level, "k")
        act = binding.activity(scenario.resolve(scenario.load("paper_one_link", ["sim.t_end=20", *ov])))
        assert act[key] == pytest.approx(level, rel=1e-3), (kind, act)
    with pytest.raises(Exception, match="sinusoid"):
        binding.bind(scenario.resolve(scenario.load("panda_pick_place")), "position", 0.97, "k")


@pytest.mark.parametrize("text, key", [
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\nbogus = 1\n'
     '[benchmark.conditions.nominal]\nset = []\n', "benchmark.bogus"),
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["nope"]\n'
     '[benchmark.conditions.nominal]\nset = []\n', "benchmark.controllers[0]"),
    ('[benchmark]\nname = "x"\narms = ["no_such_arm"]\ncontrollers = ["pd"]\n'
     '[benchmark.conditions.nominal]\nset = []\n', "benchmark.arms[0]"),
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\n'
     '[benchmark.conditions.typo]\nset = ["sim.t_endd=1"]\n', "benchmark.conditions.typo.set"),
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\n'
     '[benchmark.conditions.nominal]\nset = []\nseeds = 0\n', "benchmark.conditions.nominal.seeds"),
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\n'
     '[benchmark.conditions.r]\nset = [\'initial.random="feasible"\']\n', "initial.random"),
    ('[benchmark]\nname = "x"\narms = ["panda_pick_place"]\ncontrollers = ["pd"]\n'
     '[benchmark.conditions.p]\nbind = "position"\n', "benchmark.conditions.p.bind"),
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["sat_pd_unknown"]\n'
     '[benchmark.conditions.nominal]\nset = []\n', "benchmark.controllers[0]"),
    ('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\n'
     '[benchmark.conditions.nominal]\nset = []\n[benchmark.conditions.nominal.arm_set]\nnope = []\n',
     "benchmark.conditions.nominal.arm_set.nope"),
])
def test_bad_suite_is_one_line(tmp_path, text, key):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        benchmark.run_benchmark(f, tmp_path / "out", progress=False)
    msg = str(exc.value)
    assert "\n" not in msg and str(f) in msg and key in msg
    assert not (tmp_path / "out").exists()


def test_shipped_suites_validate():
    for name in benchmark.shipped_suites():
        cfg, _, arms = benchmark.load(name)
        assert arms and cfg.conditions
    assert {"default", "quick"} <= set(benchmark.shipped_suites())


def test_docs_figures_folder_holding_foreign_files_is_refused_before_anything_runs(tmp_path):
    """--docs PAGE writes PAGE_figures/ whole: a folder there with files this tool did not write is
    one line on --docs before the first run (not after the whole suite), nothing written."""
    docs = tmp_path / "docs" / "page.md"
    (tmp_path / "docs" / "page_figures").mkdir(parents=True)
    (tmp_path / "docs" / "page_figures" / "mine.png").write_bytes(b"x")
    out = tmp_path / "out"
    with pytest.raises(ScenarioError) as err:
        benchmark.run_benchmark("quick", out, workers=1, progress=False, docs=docs)
    assert err.value.key == "--docs" and "mine.png" in str(err.value)
    assert not out.exists() and not docs.exists()
    assert [p.name for p in (tmp_path / "docs" / "page_figures").iterdir()] == ["mine.png"]
