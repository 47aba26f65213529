"""``blf-mujoco compare``: every baseline closes the loop on the one-link arm; the files and their columns."""

import csv
import json
import tomllib
from typing import Literal

import numpy as np
import pytest

from blf_mujoco import cli, compare, runner, scenario
from blf_mujoco.errors import ScenarioError
from blf_mujoco.scenario import to_toml
from blf_mujoco.schema import StrictModel

ALL = ["blf_lwnn", "blf_rbf", "blf_none", "pd", "pd_gravity", "ctc", "ctc_oracle"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    from conftest import ROOT

    out = tmp_path_factory.mktemp("compare")
    rc = cli.main(["compare", str(ROOT / "scenarios" / "paper_one_link_corrected.toml"), "--out", str(out),
                   "--controllers", ",".join(ALL), "--set", "sim.t_end=8", "--quiet"])
    assert rc == 0
    with (out / "compare.csv").open() as fh:
        rows = {r["controller"]: r for r in csv.DictReader(fh)}
    return out, rows


def test_writes_table_csv_plots_and_each_entry(compared):
    out, rows = compared
    with (out / "compare.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header == compare.CSV_COLUMNS
    assert list(rows) == ALL  # one joint: one row per controller, in the order asked
    md = (out / "compare.md").read_text()
    for name in ALL:
        assert f"`{name}`" in md
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["steps"] == 8000
    assert "`ctc_oracle` (ORACLE)" in md
    for fig in ("compare_e1.png", "compare_tau.png", "compare_states.png"):
        assert (out / fig).stat().st_size > 10_000 and f"]({fig})" in md
    assert [r["oracle"] for r in rows.values()] == ["false"] * 6 + ["true"]
    # f - f_hat only where there is an f_hat; neurons only where there is an approximator.
    assert rows["pd"]["rms_f_tilde_settled"] == "" and rows["pd"]["neurons"] == ""
    assert float(rows["blf_lwnn"]["rms_f_tilde_settled"]) > 0 and rows["blf_lwnn"]["neurons"] == "13"
    assert rows["blf_rbf"]["neurons"] == "9" and rows["blf_none"]["neurons"] == "0"
    # Barrier columns only for the BLF law: its internals, apart from the box.
    assert rows["pd"]["barrier_violations_e2"] == "" and rows["blf_none"]["barrier_violations_e2"] == "0"
    # Failure kinds apart: the box on the realised state, saturation of the command, breakdown time.
    for name, r in rows.items():
        assert r["failed"] in ("true", "false") and r["violations_q"] != "" and r["tau_demand_steps"] != "", name
        assert (r["failed"] == "true") == (r["status"] != "ok")
        assert (r["breakdown_time"] == "") == (r["status"] != "breakdown")
        assert float(r["t_end"]) == pytest.approx(8.0, abs=1e-3), name  # one horizon for every entry
    assert "## Did the constraints hold?" in md and 'sim.on_breakdown = "continue"' in md


def test_baselines_rank_as_expected(compared):
    _, rows = compared
    settled = {k: float(r["rms_e1_settled"]) for k, r in rows.items()}
    assert settled["pd_gravity"] < 0.1 * settled["pd"]  # gravity is most of the one-link arm's f
    assert settled["blf_lwnn"] < 0.2 * settled["blf_none"]  # what the NN adds
    assert all(settled["ctc_oracle"] < v for k, v in settled.items() if k not in ("ctc_oracle", "ctc"))
    assert settled["ctc"] == pytest.approx(settled["ctc_oracle"])  # mass_scale 1: nominal = plant
    assert all(rows[k]["status"] == "ok" for k in ("blf_lwnn", "blf_none", "pd"))


def test_an_entrys_resolved_scenario_reruns_identically(compared):
    out, _ = compared
    _, r = runner.run_scenario(scenario.load(out / "pd_gravity" / "scenario.toml"), None)
    np.testing.assert_array_equal(r.series["q"], np.load(out / "pd_gravity" / "timeseries.npz")["q"])


def _with_compare(tmp_path, root, compare_table):
    table = tomllib.loads((root / "scenarios" / "paper_one_link.toml").read_text())
    table["compare"] = compare_table
    p = tmp_path / "s.toml"
    p.write_text(to_toml(table))
    return scenario.load(p)


def test_compare_tables_override_presets_or_add_entries(tmp_path, root):
    scn = _with_compare(tmp_path, root, {"pd": {"kp": 50.0}, "blf_rbf": {"approximator": {"grid_points": 4}},
                                         "soft": {"kind": "pd_gravity", "kp": 5.0, "kd": 1.0}})
    ents = {e.name: e for e in compare.entries(scn, ["pd", "blf_rbf", "soft", "blf_lwnn"])}
    assert ents["pd"].res.controller.kp == [50.0] and ents["pd"].res.controller.kd == [10.0]
    a = ents["blf_rbf"].res.controller.approximator  # validated once, held as its parameter model
    assert a.kind == "rbf" and a.grid_points == 4 and a.c_w == 0.5  # the LWNN's c_theta kept
    assert ents["soft"].res.controller.kind == "pd_gravity"
    assert ents["blf_lwnn"].res.controller.approximator.layout == "paper13"  # the scenario's own NN


@pytest.mark.parametrize("table,names,key,text", [
    ({"pd": {"kp": -1.0}}, ["pd"], "compare.pd.kp", "greater than 0"),
    ({"mine": {"kp": 1.0}}, ["mine"], "compare.mine", "kind"),
    ({}, ["lqr"], "", "unknown controller 'lqr'"),
    ({}, ["pd", "pd"], "", "twice"),
])
def test_bad_entries_are_one_error_naming_the_key(tmp_path, root, table, names, key, text):
    scn = _with_compare(tmp_path, root, table)
    with pytest.raises(ScenarioError) as exc:
        compare.entries(scn, names)
    assert exc.value.key == key and text in exc.value.message


def test_cli_bad_preset_exit_2_nothing_written(tmp_path, root):
    out = tmp_path / "o"
    rc = cli.main(["compare", str(root / "scenarios" / "paper_one_link.toml"), "--controllers", "pd,nope",
                   "--out", str(out)])
    assert rc == 2 and not out.exists()


def test_blf_presets_need_a_blf_scenario(tmp_path, root):
    table = tomllib.loads((root / "scenarios" / "paper_one_link.toml").read_text())
    table["controller"] = {"kind": "pd", "kp": 20.0}
    p = tmp_path / "pd.toml"
    p.write_text(to_toml(table))
    with pytest.raises(ScenarioError, match="BLF gains"):
        compare.entries(scenario.load(p), ["blf_none"])
    assert [e.name for e in compare.entries(scenario.load(p), ["scenario", "ctc_oracle"])] == ["scenario", "ctc_oracle"]


class _NoDefaults(StrictModel):
    kind: Literal["test_no_defaults"] = "test_no_defaults"
    kp: float  # no default: compare cannot make one up


def test_any_registered_kind_is_an_entry_with_its_defaults(tmp_path):
    from conftest import ROOT

    from blf_mujoco import plugins

    plugins.load_plugin(str(ROOT / "examples" / "my_controller.py"))
    scn = compare.load("paper_one_link", ["sim.t_end=0.2", "metrics.settle_time=0.1"])
    ents = {e.name: e for e in compare.entries(scn, ["sat_pd", "pd_gravity"])}
    assert ents["sat_pd"].res.controller.kind == "sat_pd" and ents["sat_pd"].res.controller.kp == [50.0]
    # A kind whose parameters have no defaults: one line naming what to give.
    from blf_mujoco import controllers, presets

    if "test_no_defaults" not in controllers.controller_kinds():
        controllers.register_controller("test_no_defaults", _NoDefaults, "test only")(lambda p, ctx: None)
    scn = compare.load("paper_one_link")
    with pytest.raises(ScenarioError, match=r"compare\.test_no_defaults: controller 'test_no_defaults' has no preset "
                                            r"and no default for 'kp'"):
        presets.controller_table("test_no_defaults", scn, scenario.resolve(scn), {}, "compare")
    with pytest.raises(ScenarioError, match="unknown controller 'nope'.*controller kinds"):
        presets.controller_table("nope", scn, scenario.resolve(scn), {}, "compare")


def test_every_entry_meets_the_same_draw_and_one_outside_its_domain_is_a_row(tmp_path):
    # A draw in the whole box: far from y_d(0) for the BLF's barriers (outside its domain), fine for PD.
    scn = compare.load("paper_one_link", ["sim.t_end=0.3", "metrics.settle_time=0.1", 'initial.random="box"',
                                          "scenario.seed=3"])
    out = tmp_path / "c"
    results, _ = compare.run(scn, ["blf_lwnn", "pd", "ctc"], out, "test")
    ran = {e.name: r for e, r in results if r is not None}
    outside = [e.name for e, r in results if r is None]
    assert outside == ["blf_lwnn"] and set(ran) == {"pd", "ctc"}
    assert ran["pd"].metrics["q0"] == ran["ctc"].metrics["q0"]  # the same initial state for every controller
    with (out / "compare.csv").open() as fh:
        rows = {r["controller"]: r for r in csv.DictReader(fh)}
    assert rows["blf_lwnn"]["status"] == "outside_domain" and "barrier" in rows["blf_lwnn"]["stop_reason"]
    assert (out / "blf_lwnn" / "outside_domain.json").is_file() and "outside its domain" in (out / "compare.md").read_text()
    with pytest.raises(ScenarioError, match="initial.random.*feasible"):
        compare.entries(compare.load("paper_one_link", ['initial.random="feasible"']), ["pd"])
