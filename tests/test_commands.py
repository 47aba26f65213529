"""The ``list``, ``sweep`` and ``reproduce`` commands, run in-process through ``cli.main``.

``run``, ``compare`` and ``check`` and the exit codes of bad input are covered in
tests/test_cli_exit_codes.py and tests/test_compare.py; this file runs the other commands the way a
user does and checks what they print and write.
"""

import csv
import json
import re

import pytest

from blf_mujoco import approximators, arms, cli, controllers, presets, references, reproduce, scenario

PAPER = scenario.SCENARIOS_DIR / "paper_one_link.toml"


# ----------------------------------------------------------------------------------------- list
def _listed(out: str) -> dict[str, list[str]]:
    """``blf-mujoco list``'s output as section -> names (the built-in ones on the section's line,
    then one indented line per entry from elsewhere: ``name  [origin]``)."""
    sections: dict[str, list[str]] = {}
    label = None
    for line in out.splitlines():
        if line.startswith(" "):  # an entry from a plugin, an entry point or a module:factory kind
            name, sep, origin = line.strip().partition("  [")
            assert sep and origin.endswith("]"), line
            sections[label].append(name)
            continue
        label, sep, names = line.partition(":")
        assert sep, line
        label = label.strip()
        sections[label] = [n.strip() for n in names.split(",") if n.strip()]
    return {k: sorted(v) if k not in ("scenarios", "sweeps") else v for k, v in sections.items()}


def test_list_names_everything_registered_and_shipped(capsys):
    assert cli.main(["list"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    listed = _listed(captured.out)
    shipped = scenario.shipped_scenarios()
    assert listed == {
        "models": arms.model_names(),
        "controllers": controllers.controller_kinds(),
        "approximators": approximators.approximator_kinds(),
        "references": references.reference_kinds(),
        "presets": presets.PRESETS.kinds(),
        "scenarios": [s for s in shipped if not s.startswith("sweeps/")],
        "sweeps": [s for s in shipped if s.startswith("sweeps/")],
    }
    # Not empty registries listed as such: what the docs and the shipped scenarios use is there.
    assert {"one_link", "two_link", "serial_arm", "panda", "ur5", "xarm7"} <= set(listed["models"])
    assert {"blf", "pd"} <= set(listed["controllers"]) and {"lwnn", "rbf", "none"} <= set(listed["approximators"])
    assert "paper_one_link" in listed["scenarios"] and "sweeps/paper_one_link_random_init" in listed["sweeps"]
    # Every name listed under scenarios is one that ``blf-mujoco run NAME`` finds.
    for name in listed["scenarios"] + listed["sweeps"]:
        assert scenario.locate(name).is_file(), name


# ---------------------------------------------------------------------------------------- sweep
#: Two points of the shipped one-link scenario, 0.2 s each: tau_d = 2 N m saturates the motor and
#: e2 reaches its barrier at t = 0.119 s; tau_d = 10 N m (the scenario's own) holds.
SWEEP = f"""[sweep]
name = "tiny"
base = "{PAPER}"
set = ["sim.t_end=0.2", "metrics.settle_time=0.1"]
[sweep.grid]
"constraints.tau_d" = [2.0, 10.0]
"""


def _rows(path):
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_sweep_runs_a_grid_then_resumes_it(tmp_path, capsys):
    sweep_file = tmp_path / "tiny.toml"
    sweep_file.write_text(SWEEP)
    out = tmp_path / "out"
    argv = ["sweep", str(sweep_file), "--out", str(out), "--workers", "2"]

    assert cli.main(argv) == 0  # a point that breaks down is a result of the sweep, not an error of it
    printed = capsys.readouterr().out
    rows = _rows(out / "results.csv")
    assert len(rows) == 2
    by_tau = {float(r["constraints.tau_d"]): r for r in rows}
    assert set(by_tau) == {2.0, 10.0}
    # One horizon: the point whose law breaks down goes on under its fallback to t_end, its breakdown timed.
    assert by_tau[2.0]["status"] == "breakdown" and by_tau[2.0]["failed"] == "True"
    assert 0 < float(by_tau[2.0]["breakdown_time"]) < 0.2 and float(by_tau[2.0]["t_end"]) == pytest.approx(0.2)
    assert by_tau[10.0]["status"] == "ok" and float(by_tau[10.0]["t_end"]) == pytest.approx(0.2)
    assert by_tau[10.0]["breakdown_time"] == "" and by_tau[10.0]["failed"] == "False"
    assert all(int(by_tau[10.0][c]) == 0 for c in ("violations_q", "violations_qd", "tau_demand_steps",
                                                    "barrier_violations_e1", "barrier_violations_e2"))

    summary = json.loads((out / "summary.json").read_text())
    assert {k: summary[k] for k in ("runs", "points", "distinct", "invalid", "errors", "valid", "failed",
                                    "violated", "breakdown", "diverged", "failure_rate", "resumed")} == {
        "runs": 2, "points": 2, "distinct": 2, "invalid": 0, "errors": 0, "valid": 2, "failed": 1,
        "violated": 0, "breakdown": 1, "diverged": 0, "failure_rate": 0.5, "resumed": 0}
    assert summary["name"] == "tiny" and summary["base"] == str(PAPER)
    assert "| 2 | 0 | 2 | 1 (0 / 1 / 0 / 0 / 0) | 50.0% (95 % CI 1.3%-98.7%) |" in printed and f"output: {out}" in printed
    assert (out / "summary.md").read_text() in printed
    runs = sorted((out / "runs").iterdir())
    assert [r.name for r in runs] == sorted(r["run"] for r in rows)
    for r in runs:
        assert {"params.json", "scenario.toml", "metrics.json"} <= {p.name for p in r.iterdir()}
    assert (out / "sweep_constraints_tau_d.png").is_file()

    # Run again into the same folder: both points are resumed, none rerun, the table the same.
    stamps = {r.name: (r / "metrics.json").stat().st_mtime_ns for r in runs}
    table = (out / "results.csv").read_text()
    assert cli.main(argv + ["--quiet"]) == 0
    assert capsys.readouterr().out == ""
    again = json.loads((out / "summary.json").read_text())
    assert again["resumed"] == 2 and again["runs"] == 2
    assert again["ran"] == 0 and summary["ran"] == 2
    same = lambda s: {k: v for k, v in s.items() if k not in ("resumed", "ran")}  # noqa: E731
    assert same(again) == same(summary)
    assert {r.name: (r / "metrics.json").stat().st_mtime_ns for r in runs} == stamps
    assert (out / "results.csv").read_text() == table


# ------------------------------------------------------------------------------------ reproduce
# The pages cost (2 cores): models ~2 s, reproduction ~4 s, arms ~25 s; robustness reruns a
# 1000-point sweep into runs/sweeps/ under the working folder. These tests run the two cheap ones.
FIGURE = re.compile(r"!\[[^\]]*\]\(([^)]+)\)")
#: claim row of docs/reproduction.md -> verdict per scenario (reproduce.SCENARIOS, in order).
CLAIMS = {
    "constraints never violated": ["holds", "holds"],
    "\\|e1\\| near 0 after 2 s": ["**does not hold**", "holds"],
    "f - f_hat near 0 after 2 s": ["**does not hold**", "holds"],
}


def test_reproduce_writes_the_models_and_reproduction_pages(tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    assert cli.main(["reproduce", "--docs", str(docs), "--pages", "models,reproduction"]) == 0
    assert capsys.readouterr().out.splitlines() == [f"wrote {docs / 'models.md'}", f"wrote {docs / 'reproduction.md'}"]
    assert {p.name for p in docs.iterdir()} == {"models.md", "reproduction.md", "figures"}

    # models.md: one row per registered model with its joint count, and the UR5 wrists flagged.
    text = (docs / "models.md").read_text()
    assert text.startswith("# Models\n")
    table = dict(re.findall(r"^\| `(\w+)` \| (\d+) \|", text, flags=re.M))
    assert set(table) == set(arms.model_names()) - {"file"}  # "file" needs a file: no default to show
    for name, joints in table.items():
        if name in ("one_link", "two_link", "ur5", "panda", "xarm7"):
            assert int(joints) == {"one_link": 1, "two_link": 2, "ur5": 6, "panda": 7, "xarm7": 7}[name], name
    assert re.search(r"^\| `ur5` \| wrist_1_link \|", text, flags=re.M)

    # reproduction.md: both one-link scenarios, the three claims with a verdict each, and figure
    # links that point at the figures it wrote.
    text = (docs / "reproduction.md").read_text()
    assert text.startswith("# Reproduction of sect. 4 (one-link arm)\n")
    for name in reproduce.SCENARIOS:
        assert f"- `{name}`: " in text and f"### `{name}`" in text
    # The verdicts docs/reproduction.md and docs/errata.md (E5) rest on: as published, the
    # constraints hold but neither "near 0" claim does; with c_theta = 10 all three hold.
    verdicts = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if len(cells) == 2 + len(reproduce.SCENARIOS) and cells[0] in CLAIMS:
            verdicts[cells[0]] = [c.rpartition("; ")[2] for c in cells[2:]]
    assert verdicts == CLAIMS
    links = FIGURE.findall(text)
    assert len(links) == 3 * len(reproduce.SCENARIOS)
    for link in links:
        assert (docs / link).is_file(), link
    assert sorted(p.relative_to(docs).as_posix() for p in (docs / "figures").rglob("*.png")) == sorted(links)


def test_reproduce_refuses_an_unknown_page_in_one_line_and_writes_nothing(tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    assert cli.main(["reproduce", "--docs", str(docs), "--pages", "figures"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --pages: figures: unknown page")
    for page in reproduce.PAGES:
        assert page in lines[0]
    assert list(docs.iterdir()) == []


def test_reproduce_checks_every_page_name_before_writing_any(tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    assert cli.main(["reproduce", "--docs", str(docs), "--pages", "models,figures"]) == 2
    assert list(docs.iterdir()) == []


def test_reproduce_into_a_new_docs_folder(tmp_path, capsys):
    docs = tmp_path / "new" / "docs"
    assert cli.main(["reproduce", "--docs", str(docs), "--pages", "models"]) == 0
    assert (docs / "models.md").is_file()
