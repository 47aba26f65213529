"""The CLI's exit codes over a corpus of bad inputs, and a property test of the loader and ``--set``.

Exit codes (blf_mujoco/cli.py): 0 ok, 2 invalid input (one line ``error: ...`` on stderr naming the
file and the key, nothing written, no traceback), 3 a constraint or barrier was breached, 4 the
simulation diverged, 5 MuJoCo rejected the control, 6 the controller raised (a plugin's failure).
The bad inputs are small files in ``tests/corpus/`` (see its README.md) and ``--set`` overrides;
the big ones (deep nesting) and the plugins are generated here (tests/plugin_faults.py).
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest
from plugin_faults import controller_plugin

from blf_mujoco import cli, scenario
from blf_mujoco.errors import ScenarioError, printable

CORPUS = Path(__file__).resolve().parent / "corpus"
PAPER = scenario.locate("paper_one_link")  # the shipped file: error lines name this path
SHORT_RUN = ["--set", "sim.t_end=0.05", "--set", "metrics.settle_time=0.01"]


def _deep_arrays(tmp: Path) -> Path:
    p = tmp / "deep-arrays.toml"
    p.write_text("[scenario]\nname = \"deep\"\n[extra]\nv = " + "[" * 600 + "]" * 600 + "\n")
    return p


def _deep_tables(tmp: Path) -> Path:
    p = tmp / "deep-inline-tables.toml"
    p.write_text("[scenario]\nname = \"deep\"\n[extra]\nv = " + "{a = " * 600 + "1" + "}" * 600 + "\n")
    return p


def _deep_but_parseable(tmp: Path) -> Path:  # tomllib copes with 200 levels: the schema must not
    p = tmp / "deep-200.toml"
    text = PAPER.read_text().replace("[controller.approximator]",
                                     "[controller.approximator]\ncenters = " + "[" * 200 + "]" * 200)
    p.write_text(text)
    return p


def _exits_at_import(tmp: Path) -> Path:  # a plugin whose top level raises SystemExit(0)
    return controller_plugin(tmp, "table_exits_at_import", top="raise SystemExit(0)")


def _raises_in_compute(tmp: Path) -> Path:  # a plugin controller that raises at t = 0.01 s
    return controller_plugin(tmp, "table_raises", compute='raise RuntimeError("plugin failed")')


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str | bytes, ...]  # "{file}" is the case's file, "{out}" a folder that must stay absent
    code: int
    file: Path | Callable[[Path], Path] = PAPER  # the file the error line must name
    key: str = ""  # the dotted key the error line must name (as "<file...>: <key>: ")
    texts: tuple[str, ...] = ()  # further text the error line must hold
    subprocess: bool = False  # run ``python -m blf_mujoco`` (argv given as bytes reach it undecoded)
    marks: tuple = ()


_OUTPUT_ARGS = {"run": ("--quiet", "--out", "{out}"),
                "compare": ("--quiet", "--controllers", "pd", "--out", "{out}"),
                "check": ("--json", "{out}/check.json"),
                "sweep": ("--quiet", "--workers", "1", "--out", "{out}")}


def _file(file, key: str, *texts: str, commands=("run", "compare", "check"), marks=()) -> list[Case]:
    """One case per command for a bad scenario (or sweep) file."""
    stem = file.stem if isinstance(file, Path) else file.__name__.strip("_")
    return [Case(f"{c}-{stem}", (c, "{file}", *_OUTPUT_ARGS[c]), 2, file, key, texts, marks=marks)
            for c in commands]


def _set(case_id: str, override: str | bytes, key: str, *texts: str, command="run", sub=False) -> Case:
    """A bad ``--set`` on paper_one_link."""
    return Case(f"set-{case_id}", (command, str(PAPER), "--set", override, *_OUTPUT_ARGS[command]), 2,
                PAPER, key, texts, subprocess=sub)


# sweep.load reads its file with its own code: these pass once it uses scenario.read_toml.

ARM = CORPUS / "valid-arm.toml"  # an arm from a file (arm.xml); the bad arm files replace it by --set
PICK_PLACE = scenario.locate("panda_pick_place")
TABLE = scenario.locate("two_link_table")


def _arm(case_id: str, arm_file: str, key: str, *texts: str, sets: tuple[str, ...] = (),
         commands=("run", "check")) -> list[Case]:
    """A bad arm file (or [model.params]) under valid-arm.toml."""
    extra = [a for o in ((f"model.params.file={CORPUS / arm_file}",) if arm_file else ()) + sets for a in ("--set", o)]
    return [Case(f"{c}-arm-{case_id}", (c, str(ARM), *extra, *_OUTPUT_ARGS[c]), 2, ARM, key, texts) for c in commands]


def _table(case_id: str, table_file: str, *texts: str) -> list[Case]:
    """A bad table file under two_link_table."""
    return [Case(f"{c}-table-{case_id}", (c, "two_link_table", "--set", f"reference.file={CORPUS / table_file}",
                                         *_OUTPUT_ARGS[c]), 2, TABLE, "reference.file", texts) for c in ("run", "check")]


def _empty(case_id: str, argv: tuple[str, ...], file, flag: str) -> Case:
    """An output path given as "": refused, not taken as the default."""
    return Case(f"empty-{case_id}", argv, 2, file, flag, ("is empty",))


ISSUE16: list[Case] = [
    # item 10: a waypoint segment shorter than the 1 ms check grid (y_d' 1875 rad/s at 0.25 ms)
    *[Case(f"{c}-pick-place-short-segment", (c, "panda_pick_place", "--set", "reference.t=[0.0, 0.0005, 3.0, 5.0, 6.0, 8.0]",
                                             *_OUTPUT_ARGS[c]), 2, PICK_PLACE, "reference.q",
           ("y_d'[0] exceeds the velocity bound", "1875 > b2 = 2.175", "t = 0.00025 s")) for c in ("run", "check")],
    # item 11: numbers that are not finite in an arm file, named by element
    *_arm("nan-damping", "arm-nan-damping.xml", "model.params.file", "arm-nan-damping.xml: joint 'j2': damping is not finite",
          commands=("run", "compare", "check")),
    *_arm("inf-pos", "arm-inf-pos.xml", "model.params.file", "body 'l2': pos is not finite"),
    *_arm("nan-mass", "arm-nan-mass.xml", "model.params.file", "geom in body 'l2': mass is not finite"),
    *_arm("nan-armature", "arm-nan-armature.xml", "model.params.file", "joint 'j1': armature is not finite"),
    *[Case(f"init-{f.split('.')[0]}", ("init", str(CORPUS / f)), 2, Path("init"), "MODEL", (text,))
      for f, text in (("arm-nan-damping.xml", "joint 'j2': damping is not finite"),
                      ("arm-inverted.urdf", "joint 'j2': its URDF <limit> is inverted"))],
    # item 16: URDF mimic joints, inverted limits, a lock outside the joint's range
    *_arm("mimic-actuated", "arm-mimic.urdf", "model.params.joints", "joint 'j3': mimics 'j2' (URDF <mimic>)",
          sets=('model.params.joints=["j1", "j3"]',)),
    *_arm("inverted-limit", "arm-inverted.urdf", "model.params.file",
          "joint 'j2': its URDF <limit> is inverted: lower = 1.5 > upper = -1.5"),
    *_arm("lock-outside-range", "", "model.params.lock.j3", "lock 'j3': 5 rad is outside the joint's range [-1, 1] rad",
          sets=("model.params.lock={j3 = 5.0}",)),
    # items 15, 16: table files that are not what they say
    *_table("npy-renamed", "table-npy.npz", "a single .npy array, not an .npz archive"),
    *_table("not-a-zip", "table-not-zip.npz", "is not an .npz archive"),
    *_table("complex", "table-complex.npz", "array 'q' is complex"),
    *_table("empty-csv", "table-empty.csv", "no data rows"),
    # item 15: a file name longer than NAME_MAX
    Case("out-name-too-long", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", "x" * 300), 2, PAPER, "--out",
         ("300 bytes long",)),
    Case("out-folder-name-too-long", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", "x" * 300 + "/run"), 2,
         PAPER, "--out", ("300 bytes long",)),
    Case("json-name-too-long", ("check", "paper_one_link", "--json", "j" * 260 + ".json"), 2, PAPER, "--json"),
    # item 16: an output path given as "" is not the default
    _empty("run-out", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", ""), PAPER, "--out"),
    _empty("run-video", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", "{out}", "--video", ""), PAPER, "--video"),
    _empty("compare-out", ("compare", "paper_one_link", "--controllers", "pd", "--quiet", "--out", ""), PAPER, "--out"),
    _empty("check-json", ("check", "paper_one_link", "--json", ""), PAPER, "--json"),
    _empty("sweep-out", ("sweep", "sweeps/paper_one_link_random_init", "--quiet", "--out", ""),
           Path("sweeps/paper_one_link_random_init"), "--out"),
    _empty("benchmark-out", ("benchmark", "default", "--quiet", "--out", ""), Path("default"), "--out"),
    _empty("benchmark-docs", ("benchmark", "default", "--quiet", "--docs", ""), Path("default"), "--docs"),
    _empty("reproduce-docs", ("reproduce", "--docs", ""), Path("reproduce"), "--docs"),
]

INVALID: list[Case] = [
    # the file itself: not text, not TOML, too deep for the parser
    *_file(CORPUS / "not-utf8.toml", "", "not UTF-8", "line 4"),
    *_file(CORPUS / "binary.toml", "", "not UTF-8"),
    *_file(CORPUS / "invalid-toml.toml", "", "invalid TOML"),
    *_file(CORPUS / "no-such-file.toml", "", "cannot read"),
    *_file(_deep_arrays, "", "nest too deeply"),
    *_file(_deep_tables, "", "nest too deeply"),
    *_file(CORPUS / "not-utf8.toml", "", "not UTF-8", commands=("sweep",)),
    *_file(CORPUS / "binary.toml", "", "not UTF-8", commands=("sweep",)),
    *_file(_deep_arrays, "", "nest too deeply", commands=("sweep",)),
    # one bad key
    *_file(_deep_but_parseable, "controller.approximator.centers", "nest too deeply"),
    *_file(CORPUS / "huge-int.toml", "scenario.seed", "too long"),
    *_file(CORPUS / "big-int.toml", "sim.control_decimation", "2**63"),
    *_file(CORPUS / "unknown-key.toml", "controller.k4", "unknown key"),
    *_file(CORPUS / "wrong-shape.toml", "controller.k1", "one per joint"),
    *_file(CORPUS / "wrong-type.toml", "constraints.b1"),
    *_file(CORPUS / "missing-key.toml", "constraints.b2", "missing"),
    *_file(CORPUS / "negative-gain.toml", "controller.lambda2", "greater than 0"),
    *_file(CORPUS / "bad-name.toml", "scenario.name", "safe file name"),
    *_file(CORPUS / "absolute-name.toml", "scenario.name", "safe file name"),
    *_file(CORPUS / "empty-name.toml", "scenario.name", "safe file name"),
    *_file(CORPUS / "tau-d-1e308.toml", "constraints.tau_d", "1e12"),
    *_file(CORPUS / "inf.toml", "sim.t_end", "finite"),
    *_file(CORPUS / "control-char.toml", "scenario.description", "control character"),
    *_file(CORPUS / "date.toml", "scenario.seed", "dates"),
    # --set
    _set("huge-int", "scenario.seed=" + "9" * 5000, "scenario.seed", "too long"),
    _set("huge-int-in-list", "controller.k1=[" + "7" * 5000 + "]", "controller.k1", "too long"),
    _set("huge-int-check", "scenario.seed=" + "9" * 5000, "scenario.seed", command="check"),
    _set("big-int-as-float", "constraints.tau_d=9000000000000000000", "constraints.tau_d", "1e12"),
    _set("tau_d-1e308", "constraints.tau_d=1e308", "constraints.tau_d", "1e12"),
    _set("tau_d-1e308-compare", "constraints.tau_d=1e308", "constraints.tau_d", command="compare"),
    _set("per-joint-1e300", "controller.k1=[1e300]", "controller.k1[0]", "1e12"),
    _set("approximator-huge", "controller.approximator.eta=-1e13", "controller.approximator.eta"),
    _set("subnormal", "reference.omega=5e-324", "reference.omega", "1e-12"),
    _set("deep-value", "controller.approximator.centers=" + "[" * 600 + "]" * 600,
         "controller.approximator.centers", "nest too deeply"),
    _set("deep-key", "a." * 600 + "b=1", "a.a.a", "nest too deeply"),
    _set("surrogate-in-process", "scenario.description=\udcff", "scenario.description", "UTF-8"),
    _set("surrogate-key", "scenario.\udcff=1", "scenario.\\xff", "UTF-8"),
    _set("surrogate-argv", b"scenario.description=\xff", "scenario.description", "UTF-8", sub=True),
    _set("surrogate-argv-check", b"scenario.description=\xfe\xff", "scenario.description", command="check",
         sub=True),
    _set("control-char", "scenario.description=a\x1bb", "scenario.description", "control"),
    _set("newline-in-name", 'scenario.name="a\\nb"', "scenario.name", "safe file name"),
    _set("name-dotdot", 'scenario.name="../../x"', "scenario.name", "safe file name"),
    _set("name-absolute", "scenario.name=/tmp/x", "scenario.name", "safe file name"),
    _set("name-empty", 'scenario.name=""', "scenario.name", "safe file name"),
    _set("name-dotdot-compare", 'scenario.name=".."', "scenario.name", command="compare"),
    _set("unknown-key", "controller.kk=1", "controller.kk", "unknown key"),
    _set("value-not-table", "sim.t_end.x=1", "sim.t_end", "not a table"),
    _set("no-equals", "sim.t_end", "", "expected dotted.key=value"),
    _set("negative-gain", "controller.k1=-1", "controller.k1"),
    _set("delay-past-the-run", "sensor.actuation_delay=1000000000000", "sensor.actuation_delay"),
    # sizes that drive memory: an estimate of the bytes against the memory available, before allocating
    *[_set(f"lwnn-capacity-1e12-{c}", 'controller.approximator={kind="lwnn", layout="online", capacity=1000000000000, '
           'mu=0.4, eta=100.0, c_theta=1.0}', "controller.approximator.capacity", "estimated", "limit", command=c)
      for c in ("run", "check")],
    _set("rbf-capacity-1e12", 'controller.approximator={kind="rbf", layout="online", capacity=1000000000000, width=0.4}',
         "controller.approximator.capacity", "estimated", "limit"),
    _set("ruckig-trajectory-of-1e9-s", 'reference={kind="waypoints", timing="ruckig", q=[0.2, 1.0], max_velocity=1e-9, '
         'max_acceleration=1.0, max_jerk=1.0}', "reference.q[1]", "estimated", "limit"),
    Case("set-cartesian-ik-instants", ("check", "panda_circle", "--set", "reference.sample_dt=1e-6", "--json",
                                       "{out}/check.json"), 2, scenario.locate("panda_circle"), "reference.sample_dt",
         ("100000",)),
    Case("check-samples-1e8", ("check", "paper_one_link", "--samples", "100000000", "--json", "{out}/check.json"), 2,
         PAPER, "--samples", ("at most 1000000",)),
    # a run estimated beyond an hour (1e12 control steps, 1e4 rows recorded): refused without --yes
    *[Case(f"{c}-planned-beyond-an-hour", (c, "paper_one_link", "--set", "sim.t_end=1e9", "--set",
                                           "output.record_every=100000000", *_OUTPUT_ARGS[c]), 2, PAPER, "sim.t_end",
           ("1000000000000 control steps", "--yes", "days"))
      for c in ("run", "compare")],
    # MuJoCo refuses to compile the model (a mass below mjMINVAL): one line naming the key
    Case("set-tiny-mass-scale-panda", ("run", "panda_sine", "--set", "plant.mass_scale=1e-12", "--set",
                                       "sim.t_end=0.01", "--set", "metrics.settle_time=0", "--quiet",
                                       "--out", "{out}"), 2, scenario.locate("panda_sine"), "plant.mass_scale"),
    Case("set-tiny-nominal-mass-scale-panda", ("run", "panda_sine", "--set", "nominal.mass_scale=1e-12", "--set",
                                               "sim.t_end=0.01", "--set", "metrics.settle_time=0", "--quiet",
                                               "--out", "{out}"), 2, scenario.locate("panda_sine"),
         "nominal.mass_scale"),
    # code named by a scenario: a file path never, a module only if loaded (--plugin, entry point) or allowed
    _set("kind-py-file", 'controller={kind="evil.py:whatever"}', "controller.kind", "file path"),
    _set("kind-py-file-check", 'controller={kind="evil.py:whatever"}', "controller.kind", "file path", command="check"),
    _set("approximator-py-file", 'controller.approximator={kind="evil.py:f"}', "controller.approximator.kind",
         "file path", command="check"),
    _set("reference-py-file", 'reference={kind="./evil.py:f"}', "reference.kind", "file path", command="check"),
    _set("model-py-file", 'model={name="/tmp/evil.py:f"}', "model.name", "file path", command="check"),
    _set("kind-stdlib", 'controller={kind="this:x"}', "controller.kind", "not loaded", command="check"),
    _set("model-stdlib", 'model={name="os:system"}', "model.name", "not loaded", command="check"),
    _set("kind-not-a-module", 'controller={kind="my module:f"}', "controller.kind", "not a module name"),
    Case("allow-import-a-file", ("check", str(PAPER), "--allow-import", "./evil.py"), 2,
         Path("--allow-import ./evil.py"), "", ("file path",)),
    # a plugin that ends the interpreter at import: one line, exit 2
    Case("plugin-systemexit-at-import", ("run", "paper_one_link", "--plugin", "{file}", "--quiet", "--out", "{out}"),
         2, _exits_at_import, "", ("error: --plugin ", "cannot import: SystemExit: 0")),
    # outputs that cannot be written: refused before the run
    Case("out-is-a-file", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", str(CORPUS / "README.md")), 2,
         scenario.locate("paper_one_link"), "--out"),
    Case("out-under-proc", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", "/proc/blf"), 2,
         scenario.locate("paper_one_link"), "--out"),
    Case("out-dev-null", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", "/dev/null"), 2,
         scenario.locate("paper_one_link"), "--out"),
    # issue 16: inputs that were accepted wrongly or failed with a traceback
    *ISSUE16,
]

#: Runs that end with exit 0 (ok) or 3 (a barrier breached): they write their outputs.
VALID: list[Case] = [
    Case("ok-short-run", ("run", "paper_one_link", *SHORT_RUN, "--quiet", "--out", "{out}"), 0),
    # a seed beyond int64, as Gymnasium's reset(seed=2**64) records it (docs/gymnasium.md#seeding)
    Case("seed-beyond-int64", ("run", "paper_one_link", "--set", "scenario.seed=18446744073709551616", *SHORT_RUN,
                               "--quiet", "--out", "{out}"), 0),
    Case("ok-arm-file", ("run", str(ARM), "--quiet", "--out", "{out}"), 0),  # the base of the bad arm cases
    Case("ok-arm-mimic-welded", ("run", str(ARM), "--set", f"model.params.file={CORPUS / 'arm-mimic.urdf'}",
                                 "--quiet", "--out", "{out}"), 0),
    Case("ok-byte-order-mark", ("run", str(CORPUS / "valid-bom.toml"), *SHORT_RUN, "--quiet", "--out", "{out}"), 0),
    Case("breach", ("run", "paper_one_link", "--set", "constraints.tau_d=2.0", "--set", "sim.t_end=5",
                    "--quiet", "--out", "{out}"), 3),
]

#: Runs that end 4 (diverged) or 5 (MuJoCo rejected the control): they keep their logs too.
DIVERGED: list[Case] = [
    Case("diverged", ("run", "paper_one_link", "--set", "sim.t_end=1", "--set", "metrics.settle_time=0.1",
                      "--set", 'disturbances=[{kind="step", amplitude=1e12, t_on=0.5}]', "--quiet",
                      "--out", "{out}"), 4),
    Case("rejected", ("run", "paper_one_link", "--set", "sim.t_end=1", "--set", "metrics.settle_time=0.1",
                      "--set", "constraints.tau_d=1e12", "--set", 'controller={kind="pd", kp=1e12}', "--quiet",
                      "--out", "{out}"), 5),
]

#: Runs that end 6 (the controller raised in compute: status "error"): they keep their logs too.
ERROR: list[Case] = [
    Case("plugin-raises-in-compute", ("run", "paper_one_link", "--plugin", "{file}", *SHORT_RUN, "--set",
                                      'controller={kind="table_raises"}', "--quiet", "--out", "{out}"), 6,
         _raises_in_compute),
]

CASES = INVALID + VALID + DIVERGED + ERROR


def _invoke(case: Case, tmp_path: Path, capsys, monkeypatch) -> tuple[int, str, str, Path]:
    file = case.file(tmp_path) if callable(case.file) else case.file
    out = tmp_path / "out"
    argv = [a.replace("{file}", str(file)).replace("{out}", str(out)) if isinstance(a, str) else a
            for a in case.argv]
    monkeypatch.chdir(tmp_path)  # a default output folder would be tmp_path/runs
    if case.subprocess:
        proc = subprocess.run([sys.executable, "-m", "blf_mujoco", *argv], capture_output=True,
                              cwd=tmp_path, timeout=120)
        return (proc.returncode, proc.stdout.decode("utf-8", "backslashreplace"),
                proc.stderr.decode("utf-8", "backslashreplace"), file)
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err, file


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=c.marks) for c in CASES])
def test_exit_codes(case: Case, tmp_path, capsys, monkeypatch):
    code, out, err, file = _invoke(case, tmp_path, capsys, monkeypatch)
    assert "Traceback" not in out + err, err
    assert code == case.code, err
    assert not (tmp_path / "runs").exists()
    if case.code == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        assert printable(str(file)) in lines[0], lines[0]
        if case.key:  # the key (or its start) right after the source
            assert f"): {case.key}" in lines[0] or f"{printable(str(file))}: {case.key}" in lines[0], lines[0]
        for text in case.texts:
            assert text in lines[0], lines[0]
        assert not (tmp_path / "out").exists(), "an invalid input wrote outputs"
        assert out == ""
    else:
        resolved = tmp_path / "out" / "scenario.toml"
        assert resolved.is_file() and resolved.stat().st_size > 0
        scenario.load(resolved)  # the written scenario reads back


# ------------------------------------------------------------------------------- property test
def _flat_keys(table: dict, prefix: str = "") -> list[str]:
    keys = []
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        keys.append(key)
        if isinstance(v, dict):
            keys += _flat_keys(v, key)
    return keys


def test_set_overrides_load_or_fail_with_one_line(tmp_path, capsys, monkeypatch):
    """Random ``--set`` overrides of paper_one_link: load + resolve succeeds (and then, for a few of
    them, a 0.01 s run works and writes a scenario.toml that reads back), or raises a ScenarioError
    whose text is one line naming the file; never any other exception."""
    pytest.importorskip("hypothesis")
    import tomllib

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    known = _flat_keys(tomllib.loads(PAPER.read_text())) + [
        "sensor.q_noise", "sensor.actuation_delay", "plant.mass_scale", "plant.payload.mass",
        "plant.random.mass_scale", "disturbances", "video.fps", "output.record_every", "output.plots",
        "initial.random", "initial.random_fraction", "sim.engine", "model.params", "model.params.n",
        "nominal.mass_scale", "compare.pd.kp", "controller.approximator.layout",
        "controller.approximator.grid_points"]
    word = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=6)
    keys = st.one_of(
        st.sampled_from(known),
        st.lists(word, min_size=1, max_size=3).map(".".join),
        st.tuples(st.sampled_from(known), word).map(".".join),
        st.text(max_size=12),
    )
    surrogates = st.text(alphabet=st.characters(min_codepoint=0xDC80, max_codepoint=0xDCFF), min_size=1,
                         max_size=3)
    scalars = st.one_of(
        st.booleans(), st.integers(-3, 10), st.integers(), st.integers(-2**70, 2**70),
        st.floats(-3.0, 3.0), st.floats(), st.text(max_size=8), surrogates, st.dates(),
        st.sampled_from(["one_link", "two_link", "serial_arm", "blf", "pd", "ctc", "sinusoid", "setpoint",
                         "lwnn", "rbf", "none", "grid", "online", "explicit", "Euler", "python", "box",
                         "feasible", "white", "step"]),
    )
    values = st.recursive(scalars, lambda c: st.lists(c, max_size=3) | st.dictionaries(word, c, max_size=3),
                          max_leaves=8)

    def toml(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return repr(v) if v == v and abs(v) != float("inf") else {"nan": "nan", "inf": "inf",
                                                                         "-inf": "-inf"}[repr(v)]
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list):
            return "[" + ", ".join(toml(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {toml(x)}" for k, x in v.items()) + "}"
        return v.isoformat()  # a date

    raw = st.one_of(values.map(toml), st.text(max_size=12), surrogates,
                    st.just("9" * 5000), st.just("[" * 600 + "]" * 600))
    numeric = ["initial.q", "initial.qd", "controller.k1", "controller.k2", "controller.k3",
               "controller.lambda1", "controller.lambda2", "constraints.b1", "constraints.tau_d",
               "reference.amplitude", "reference.omega", "controller.approximator.mu",
               "controller.approximator.eta", "sensor.q_noise"]
    plausible = st.tuples(st.sampled_from(numeric), st.floats(0.0, 2.0).map(repr)).map("=".join)
    overrides = st.one_of(st.lists(st.tuples(keys, raw).map("=".join), min_size=1, max_size=3),
                          st.lists(plausible, min_size=1, max_size=2))  # these often load and run
    runs = []

    @settings(max_examples=100, deadline=None, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(overrides)
    def check(ovs):
        try:
            scenario.resolve(scenario.load(PAPER, ovs))
        except ScenarioError as exc:
            text = str(exc)
            assert len(text.splitlines()) == 1 and text.startswith(str(PAPER)), text
            text.encode("utf-8")  # printable: no surrogates
            return
        if len(runs) >= 3:
            return
        out = tmp_path / f"run{len(runs)}"
        argv = ["run", str(PAPER)] + [a for o in ovs for a in ("--set", o)]
        argv += ["--set", "sim.t_end=0.01", "--set", "metrics.settle_time=0", "--quiet", "--out", str(out)]
        code = cli.main(argv)
        err = capsys.readouterr().err
        runs.append((ovs, code))
        assert code in (0, 2, 3, 4), (ovs, code, err)
        if code == 2:
            assert len(err.splitlines()) == 1 and err.startswith("error: "), err
        else:
            scenario.load(out / "scenario.toml")

    monkeypatch.chdir(tmp_path)
    check()
    assert not (tmp_path / "runs").exists()


# ------------------------------------------------------------------------ the planned wall time
def test_a_long_plan_is_announced_on_stderr_and_refused_beyond_the_limit_without_yes(tmp_path, capsys, monkeypatch):
    from blf_mujoco import runner

    res = scenario.resolve(scenario.load(PAPER, ["sim.t_end=0.05", "metrics.settle_time=0.01"]))
    # The estimate: control steps x a per-step cost per engine and joint count, x 1.5 per further physics step.
    assert runner.estimate_wall_s(res, "compiled") == pytest.approx(50 * (2.6 + 1.25) * 1e-6)
    assert runner.estimate_wall_s(res, "python") == pytest.approx(50 * 252.0 * 1e-6)
    dec = scenario.resolve(scenario.load(PAPER, ["sim.t_end=0.05", "metrics.settle_time=0.01",
                                                 "sim.control_decimation=5"]))
    assert runner.estimate_wall_s(dec, "compiled") == pytest.approx(10 * (3.85 + 4 * 1.8) * 1e-6)
    run = ["run", str(PAPER), *SHORT_RUN, "--out", str(tmp_path / "r")]
    monkeypatch.setattr(runner, "ANNOUNCE_WALL_S", 1e-6)
    assert cli.main(run) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["paper_one_link: 50 control steps (0.05 s simulated, compiled engine): estimated wall time up to "
                   "0.000192 s"], err
    assert cli.main(run + ["--quiet"]) == 0  # not with --quiet
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(runner, "MAX_ESTIMATED_WALL_S", 1e-6)
    for argv in (run + ["--quiet"], ["compare", str(PAPER), *SHORT_RUN, "--controllers", "pd,blf_lwnn", "--out",
                                     str(tmp_path / "c")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and f"{PAPER}" in err[0] and ": sim.t_end: " in err[0] and "--yes" in err[0], err
        assert not (tmp_path / "c").exists()
        assert cli.main(argv + ["--yes"]) == 0
        capsys.readouterr()
    assert (tmp_path / "c" / "compare.md").is_file()


# ------------------------------------------------------------------------------- MuJoCo's warnings
def test_mujoco_warnings_are_counted_and_printed_only_without_quiet(tmp_path):
    """MuJoCo's own warnings go to the ``mujoco`` logger: stderr without --quiet, nothing with it;
    metrics["mujoco_warnings"] counts them either way, and MuJoCo's default handler (which prints
    and appends to MUJOCO_LOG.TXT in the current folder) never runs."""
    diverges = ["run", "paper_one_link", "--set", "sim.t_end=1", "--set", "metrics.settle_time=0.1",
                "--set", 'disturbances=[{kind="step", amplitude=1e12, t_on=0.5}]']
    for quiet in (True, False):
        out = tmp_path / f"quiet-{quiet}"
        proc = subprocess.run([sys.executable, "-m", "blf_mujoco", *diverges, "--out", str(out),
                               *(["--quiet"] if quiet else [])], capture_output=True, cwd=tmp_path, timeout=120)
        assert proc.returncode == 4, proc.stderr
        assert json.loads((out / "metrics.json").read_text())["mujoco_warnings"]["mjWARN_BADQACC"] >= 1
        err = proc.stderr.decode()
        if quiet:
            assert err == "" and proc.stdout == b""
        else:
            assert "Nan, Inf or huge value in QACC" in err
    # a file MuJoCo warns about while reading it, refused: the one line of the error only
    proc = subprocess.run([sys.executable, "-m", "blf_mujoco", "check", str(ARM), "--set",
                           f"model.params.file={CORPUS / 'arm-nan-damping.xml'}"], capture_output=True, cwd=tmp_path,
                          timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.decode().splitlines()) == 1 and proc.stdout == b""
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
