"""What a newcomer meets on a fresh clone (issue 18 item 7): each friction fixed, each tested here.

(a) every code block of docs/extending.md runs; (b) the nominal model's methods are named there;
(c) examples/ ships in the wheel (blf_mujoco.examples); (d) ``init`` writes the arm path relative
to the scenario's folder; (e) a ``--set`` path is written absolute into the resolved scenario;
(f) ``--plugin NAME`` finds a module in the current directory; (g) a resolved scenario records the
plugins it needs and says so when rerun without them; (h) a run no longer than
``metrics.settle_time`` settles at a stated fraction of t_end; (i) breach messages and plots name
the arm's joints; (j) ``--help`` says what the tool is.
"""

from __future__ import annotations

import re
import shlex
import sys
import tomllib
from pathlib import Path

import pytest

import blf_mujoco
from blf_mujoco import cli, plots, runner, scenario
from blf_mujoco.errors import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
EXTENDING = ROOT / "docs" / "extending.md"
FENCE = re.compile(r"^( *)```(\w*)\n(.*?)^\1```$", re.S | re.M)


def _blocks(lang: str) -> list[str]:
    text = EXTENDING.read_text(encoding="utf-8")
    return [re.sub(rf"^{m.group(1)}", "", m.group(3), flags=re.M) for m in FENCE.finditer(text) if m.group(2) == lang]


# ------------------------------------------------------------------------- (a) docs/extending.md
def test_every_code_block_of_extending_md_is_fenced_with_its_language():
    text = EXTENDING.read_text(encoding="utf-8")
    langs = [m.group(2) for m in FENCE.finditer(text)]
    assert langs and set(langs) <= {"python", "sh", "text"}, langs
    outside = FENCE.sub("", text)
    indented = [ln for ln in outside.splitlines() if ln.startswith("    ") and not ln.lstrip().startswith(("-", "|"))]
    assert not [ln for ln in indented if re.match(r"\s+(import |from |blf-mujoco |r = |error: )", ln)], indented


@pytest.mark.parametrize("i", range(len(_blocks("python"))))
def test_the_python_blocks_of_extending_md_run(i, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the scripting example writes runs/mine
    exec(compile(_blocks("python")[i], f"docs/extending.md python block {i}", "exec"), {"__name__": "__doc__"})


@pytest.mark.parametrize("i", range(len(_blocks("sh"))))
def test_the_shell_blocks_of_extending_md_run(i, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # they name examples/ from the checkout's root
    argv = shlex.split(_blocks("sh")[i].strip())
    assert argv[0] == "blf-mujoco"
    # As written, shortened (the command's behaviour, not its length, is what is checked).
    rc = cli.main(argv[1:] + ["--set", "sim.t_end=0.5", "--out", str(tmp_path / "out"), "--quiet"])
    assert rc == 0 and (tmp_path / "out" / "metrics.json").is_file()


# ------------------------------------------------------------------------- (b) the nominal model
def test_the_nominal_models_methods_are_named_and_exist():
    from blf_mujoco.plant import NominalModel

    text = EXTENDING.read_text(encoding="utf-8")
    for method in ("update", "gravity", "dynamics", "solve"):
        assert f"`{method}(" in text and callable(getattr(NominalModel, method)), method


# ------------------------------------------------------------------------- (c) examples in the wheel
def test_the_examples_are_a_package_of_the_wheel():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    st = project["tool"]["setuptools"]
    assert st["package-dir"]["blf_mujoco.examples"] == "examples"
    assert "blf_mujoco.examples" in st.get("packages", ["blf_mujoco.examples"])
    assert {"*.py", "*.toml", "*.xml"} <= set(st["package-data"]["blf_mujoco.examples"])
    shipped = {p.name for p in (ROOT / "examples").iterdir() if p.is_file()}
    assert shipped and all(Path(n).suffix in (".py", ".toml", ".xml") for n in shipped), shipped
    assert (ROOT / "examples" / "__init__.py").is_file()  # tests/test_wheel.py installs it and reads it back


# ------------------------------------------------------------------------- (d) init: relative arm
def test_init_writes_the_arm_relative_to_the_scenario_folder(tmp_path, monkeypatch, capsys):
    (tmp_path / "arms").mkdir()
    (tmp_path / "arms" / "my_arm.xml").write_bytes((ROOT / "examples" / "my_arm.xml").read_bytes())
    (tmp_path / "scen").mkdir()
    monkeypatch.chdir(tmp_path)
    assert cli.main(["init", "arms/my_arm.xml"]) == 0  # printed: relative to the current directory
    assert tomllib.loads(capsys.readouterr().out)["model"]["params"]["file"] == "arms/my_arm.xml"
    assert cli.main(["init", "arms/my_arm.xml", "--out", "scen/s.toml"]) == 0
    text = (tmp_path / "scen" / "s.toml").read_text()
    assert tomllib.loads(text)["model"]["params"]["file"] == "../arms/my_arm.xml" and str(tmp_path) not in text
    assert cli.main(["init", "arms/my_arm.xml", "--out", "scen/s.toml"]) == 2  # never overwritten
    # The folder moves as a whole and still loads, from any directory.
    moved = tmp_path / "moved"
    (tmp_path / "arms").rename(tmp_path / "arms2")
    (moved / "arms").mkdir(parents=True)
    (moved / "scen").mkdir()
    (moved / "arms" / "my_arm.xml").write_bytes((tmp_path / "arms2" / "my_arm.xml").read_bytes())
    (moved / "scen" / "s.toml").write_text(text)
    monkeypatch.chdir(ROOT)
    res = scenario.resolve(scenario.load(moved / "scen" / "s.toml"))
    assert Path(res.model_params.file) == (moved / "arms" / "my_arm.xml").resolve()


# ------------------------------------------------------------------------- (e) --set paths
def test_a_set_path_is_written_absolute_and_reruns_from_anywhere(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    csv = (scenario.SCENARIOS_DIR / "data" / "two_link_table.csv").read_bytes()
    (work / "mine.csv").write_bytes(csv)
    monkeypatch.chdir(work)
    out = tmp_path / "run"
    assert cli.main(["run", "two_link_table", "--set", "reference.file=mine.csv", "--set", "sim.t_end=0.05",
                     "--out", str(out), "--quiet"]) == 0
    resolved = out / "scenario.toml"
    assert tomllib.loads(resolved.read_text())["reference"]["file"] == str((work / "mine.csv").resolve())
    monkeypatch.chdir(tmp_path)  # elsewhere: the resolved file reruns
    _, r = runner.run_scenario(scenario.load(resolved), None)
    assert r.metrics["status"] == "ok"
    scenarios_md = (ROOT / "docs" / "scenarios.md").read_text()
    assert "written absolute" in scenarios_md


# ------------------------------------------------------------------------- (f), (g) plugins
PLUGIN = '''
from typing import Literal

import numpy as np

from blf_mujoco.controllers import Controller, register_controller
from blf_mujoco.schema import StrictModel


class P(StrictModel):
    kind: Literal["newcomer_zero"] = "newcomer_zero"


class Zero(Controller):
    signals, barriers = {}, {}

    def reset(self, q, qd, ref):
        pass

    def compute(self, t, q, qd, ref, tau):
        tau[:] = 0.0


@register_controller("newcomer_zero", P, "zero torque (tests/test_newcomer.py)")
def build(p, ctx):
    return Zero()
'''


def test_plugin_by_name_from_the_cwd_and_the_resolved_scenario_says_it_needs_it(tmp_path, monkeypatch, capsys):
    from blf_mujoco import plugins

    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", ".", str(tmp_path))])
    monkeypatch.setattr(plugins, "_LOADED", [])  # this process's plugins: only this test's, and only here
    (tmp_path / "newcomer_cwd_plugin.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    rc = cli.main(["run", "paper_one_link", "--plugin", "newcomer_cwd_plugin", "--set", 'controller={kind="newcomer_zero"}',
                   "--set", "sim.t_end=0.05", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert sys.path[-1] == str(tmp_path)  # appended, after every installed module
    header = (out / "scenario.toml").read_text().splitlines()[:2]
    assert header[1] == "# needs: --plugin newcomer_cwd_plugin", header
    # Rerun without it (here: a kind no process has registered), the error says what to give.
    text = (out / "scenario.toml").read_text().replace('kind = "newcomer_zero"', 'kind = "newcomer_unregistered"')
    (tmp_path / "again.toml").write_text(text)
    with pytest.raises(ScenarioError, match=r"controller\.kind: unknown controller .* give --plugin newcomer_cwd_plugin\)$"):
        scenario.load(tmp_path / "again.toml")


def test_needs_line_names_plugin_files_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = scenario.needs_line(["mine.py", "pkg.mod", "--allow-import=other"])
    assert line == f"# needs: --plugin {tmp_path / 'mine.py'} --plugin pkg.mod --allow-import other\n"
    assert scenario.needs_line([]) == ""


# ------------------------------------------------------------------------- (h) a short run
def test_a_run_no_longer_than_settle_time_settles_at_a_stated_fraction(tmp_path):
    r = blf_mujoco.run("paper_one_link", "sim.t_end=0.05", out=tmp_path / "short")  # settle_time is 2 s
    assert r.status == "ok" and r.metrics["settle_time"] == pytest.approx(scenario.SETTLE_FRACTION * 0.05)
    assert tomllib.loads((tmp_path / "short" / "scenario.toml").read_text())["metrics"]["settle_time"] == \
        pytest.approx(0.025)
    assert f"{scenario.SETTLE_FRACTION:g} x" in (ROOT / "docs" / "scenarios.md").read_text()


# ------------------------------------------------------------------------- (i) joint names
def test_a_breach_names_the_arms_joint():
    r = blf_mujoco.run("paper_one_link", ["constraints.tau_d=2.0", "sim.t_end=5"])
    res = scenario.resolve(scenario.load("paper_one_link"))
    assert r.status == "breakdown" and f"(joint {res.joint_names[0]})" in r.metrics["stop_reason"]


def test_the_breach_of_a_two_link_arm_names_its_joint():
    from blf_mujoco.controllers.blf import breach_from_code

    setup = runner.build(scenario.resolve(scenario.load("two_link_sine")))
    b = breach_from_code(2 + 2, setup.controller, 1.5)  # code n + 2: e2 of the second joint
    assert b.signal == "e2" and b.joint == 1 and b.name == setup.resolved.joint_names[1]
    assert str(b).endswith(f"(joint {setup.resolved.joint_names[1]})")


def test_plots_title_the_columns_with_the_joint_names():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    plots._decorate(ax, None, 1, 0, 2, 2, "q (rad)", ["shoulder", "elbow"])
    assert ax.get_title() == "elbow"
    plots._decorate(ax, None, 1, 0, 2, 2, "q (rad)")
    assert ax.get_title() == "joint 2"
    plt.close(fig)


# ------------------------------------------------------------------------- (j) --help
def test_help_says_what_the_tool_is(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and "The ``blf-mujoco`` command." not in out
    assert "MuJoCo testbed" in out and "Wang, Sun, Pan & Yu" in out and out.count("Exit codes") == 1
