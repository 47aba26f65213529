"""The examples of docs/extending.md: a controller, an approximator and an arm from outside the
package, through run, compare, a local sweep and a Dask sweep."""

import csv
import json
from pathlib import Path

import pytest

from blf_mujoco import cli, plugins, sweep

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SAT_PD = 'controller={kind="sat_pd", kp=50.0, kd=10.0}'
SHORT = ["--set", "sim.t_end=1.0", "--set", "metrics.settle_time=0.5"]


def _metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def test_a_controller_from_a_file_runs_and_compares(tmp_path, capsys):
    plugin = ["--plugin", str(EXAMPLES / "my_controller.py")]
    out = tmp_path / "run"
    assert cli.main(["run", "paper_one_link", *plugin, *SHORT, "--set", SAT_PD, "--out", str(out), "--quiet"]) == 0
    m = _metrics(out)
    assert m["status"] == "ok" and m["engine"] == "python" and max(m["max_abs_tau"]) <= 0.9 * 10.0 + 1e-12
    assert 'kind = "sat_pd"' in (out / "scenario.toml").read_text()
    # compare: the example beside a built-in preset, as a [compare.<name>] table
    cmp_out = tmp_path / "cmp"
    assert cli.main(["compare", "paper_one_link", *plugin, *SHORT, "--set",
                     'compare.sat={kind="sat_pd", kp=50.0, kd=10.0}', "--controllers", "pd,sat",
                     "--out", str(cmp_out), "--quiet"]) == 0
    rows = list(csv.DictReader((cmp_out / "compare.csv").open()))
    assert {r["controller"] for r in rows} == {"pd", "sat"} and {r["kind"] for r in rows} == {"pd", "sat_pd"}
    # list says where it came from
    capsys.readouterr()
    assert cli.main(["list", *plugin]) == 0
    assert f"sat_pd  [--plugin {EXAMPLES / 'my_controller.py'}]" in capsys.readouterr().out


def _sweep_file(tmp_path: Path) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(f'[sweep]\nname = "sat"\nbase = "{(EXAMPLES.parent / "scenarios" / "paper_one_link.toml")}"\n'
                 f'set = ["sim.t_end=0.5", "metrics.settle_time=0.2", \'controller={{kind="sat_pd", kp=30.0, kd=10.0}}\']\n'
                 f'[sweep.grid]\n"controller.kp" = [30.0, 50.0]\n')
    return p


def test_a_controller_from_a_file_runs_in_a_local_sweep(tmp_path):
    assert cli.main(["sweep", str(_sweep_file(tmp_path)), "--plugin", str(EXAMPLES / "my_controller.py"),
                     "--workers", "2", "--out", str(tmp_path / "local"), "--quiet"]) == 0
    rows = list(csv.DictReader((tmp_path / "local" / "results.csv").open()))
    assert len(rows) == 2 and {r["status"] for r in rows} == {"ok"}  # the spawned workers loaded the plugin


def test_a_controller_from_a_file_runs_in_a_dask_sweep(tmp_path):
    distributed = pytest.importorskip("distributed")
    plugins.load_plugin(str(EXAMPLES / "my_controller.py"))  # as --plugin does; the workers load it too
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        summary = sweep.run_sweep(_sweep_file(tmp_path), tmp_path / "dask", executor="dask",
                                  address=cluster.scheduler_address, progress=False)
    assert summary["runs"] == 2 and summary["failed"] == 0 and summary.get("errors", 0) == 0


def test_an_approximator_named_by_module_and_factory(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))  # the module is importable by name
    kind = 'controller.approximator={kind="my_approximator:build_linear", eta=20.0, c_w=20.0}'
    out = tmp_path / "run"
    # a scenario imports no module by itself: --allow-import lets it import this one
    assert cli.main(["run", "paper_one_link_corrected", "--allow-import", "my_approximator", "--set", "sim.t_end=4",
                     "--set", kind, "--out", str(out), "--quiet"]) == 0
    m = _metrics(out)
    assert m["status"] == "ok" and m["neurons"] == 1
    assert m["rms_f_tilde_settled"][0] < 0.5 * m["rms_f_settled"][0]  # it learns part of f
    # the resolved scenario names it the same way, so it reruns wherever the module is loaded
    assert 'kind = "my_approximator:build_linear"' in (out / "scenario.toml").read_text()
    assert cli.main(["run", str(out / "scenario.toml"), "--allow-import", "my_approximator", "--out",
                     str(tmp_path / "again"), "--quiet"]) == 0
    assert _metrics(tmp_path / "again")["rms_e1"] == m["rms_e1"]


def test_an_arm_from_the_users_mjcf_file(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", str(EXAMPLES / "my_arm.toml"), "--plugin", str(EXAMPLES / "my_arm.py"),
                     "--out", str(out), "--quiet"]) == 0
    m = _metrics(out)
    assert m["status"] == "ok" and all(sum(v) == 0 for v in m["violations"].values())
    assert m["rms_e1_settled"][0] < 0.02 and m["rms_e1_settled"][1] < 0.02


def test_bad_plugins_are_one_line_errors(tmp_path, capsys):
    assert cli.main(["run", "paper_one_link", "--plugin", str(tmp_path / "missing.py"), "--out",
                     str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--plugin" in err and "Traceback" not in err
    assert cli.main(["run", "paper_one_link", "--allow-import", "no_such_module", "--set",
                     'controller={kind="no_such_module:factory"}', "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "controller.kind" in err and "no_such_module" in err
    assert not (tmp_path / "r").exists()
