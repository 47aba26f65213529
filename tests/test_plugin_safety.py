"""Code a user plugs in: what a scenario can make run, what a plugin can change, how its faults end.

- A scenario alone imports nothing: ``module:factory`` only for a module loaded by ``--plugin`` or an
  entry point, or allowed by ``--allow-import``; a file path never (docs/extending.md).
- A controller gets q, q', the reference and the constraint box read-only.
- A plugin's faults are one line (exit 2, nothing written) when it is imported or built, and a run
  with status "error" (exit 6, outputs kept) when it raises in ``compute``; SystemExit is a fault
  like any other, KeyboardInterrupt still interrupts.

The plugins are written into each test's folder (tests/plugin_faults.py).
"""

from __future__ import annotations

import csv
import json
import sys
import zlib
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest
from plugin_faults import controller_plugin, set_controller

from blf_mujoco import cli, plugins
from blf_mujoco.registry import registries

SHORT = ["--set", "sim.t_end=0.05", "--set", "metrics.settle_time=0.01"]


@pytest.fixture(autouse=True)
def _own_plugin_state(monkeypatch):
    """This test's --plugin and --allow-import, and what its plugins registered, end with it (later
    sweeps in this process would hand them to their workers, these modules' folders go with the
    test, and e.g. ``reproduce`` builds every registered model)."""
    for name in ("_LOADED", "_LOADED_MODULES", "_ALLOWED"):
        if hasattr(plugins, name):
            monkeypatch.setattr(plugins, name, type(getattr(plugins, name))(getattr(plugins, name)))
    regs = registries()
    before = {name: set(reg.kinds()) for name, reg in regs.items()}
    yield
    for name, reg in regs.items():
        for kind in set(reg.kinds()) - before[name]:
            reg.remove(kind)


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _one_line(err: str, *texts: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for text in texts:
        assert text in lines[0], lines[0]
    return lines[0]


def _metrics(folder: Path) -> dict:
    return json.loads((folder / "metrics.json").read_text())


# ------------------------------------------------------------------ item 5: code run from data
EVIL = """from pathlib import Path
Path(__file__).with_name("ran").write_text("evil ran")  # top-level code: must never run
"""

#: --set arguments naming ``kind`` at each key a scenario can name code at
KEYS = {"controller.kind": 'controller={{kind="{}"}}',
        "controller.approximator.kind": 'controller.approximator={{kind="{}"}}',
        "reference.kind": 'reference={{kind="{}"}}',
        "model.name": 'model={{name="{}"}}'}


@pytest.mark.parametrize("key", KEYS)
@pytest.mark.parametrize("kind, text", [("evil.py:whatever", "file path"), ("./evil:whatever", "file path"),
                                        ("evil:whatever", "not loaded"), ("this:x", "not loaded")])
def test_a_scenario_alone_imports_no_code(key, kind, text, tmp_path, capsys, monkeypatch):
    (tmp_path / "evil.py").write_text(EVIL)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # importable by name, as the current folder is for python -m
    already = "this" in sys.modules
    for command in ("check", "run"):
        argv = [command, "paper_one_link", "--set", KEYS[key].format(kind)]
        code, out, err = _cli(capsys, *argv, *(["--out", str(tmp_path / "out")] if command == "run" else []))
        assert code == 2 and out == ""
        _one_line(err, f": {key}: ", text)
    assert not (tmp_path / "ran").exists() and "evil" not in sys.modules
    assert ("this" in sys.modules) == already
    assert not (tmp_path / "out").exists()


def test_a_file_path_is_refused_whatever_the_flags(tmp_path, capsys, monkeypatch):
    plugin = controller_plugin(tmp_path, "flagged_pd")
    monkeypatch.syspath_prepend(str(tmp_path))
    for kind in (f"{plugin}:build", "flagged_pd.py:build", "./flagged_pd:build"):
        code, _, err = _cli(capsys, "check", "paper_one_link", "--plugin", str(plugin), "--allow-import", "flagged_pd",
                            *set_controller(kind))
        assert code == 2
        _one_line(err, ": controller.kind: ", "file path")
    code, _, err = _cli(capsys, "check", "paper_one_link", "--allow-import", "./flagged_pd.py")
    assert code == 2
    _one_line(err, "error: --allow-import ./flagged_pd.py: ", "file path")


def test_an_allowed_module_is_imported_when_a_scenario_names_it_and_only_then(tmp_path, capsys, monkeypatch):
    controller_plugin(tmp_path, "allowed_pd")
    controller_plugin(tmp_path, "other_pd")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert _cli(capsys, "check", "paper_one_link", "--allow-import", "allowed_pd")[0] == 0
    assert "allowed_pd" not in sys.modules  # allowed, not named: not imported
    out = tmp_path / "run"
    code, _, err = _cli(capsys, "run", "paper_one_link", "--allow-import", "allowed_pd", *SHORT,
                        *set_controller("allowed_pd:build", fail_at=-1.0), "--out", str(out), "--quiet")
    assert code == 0, err
    assert 'kind = "allowed_pd:build"' in (out / "scenario.toml").read_text()
    assert "--allow-import=allowed_pd" in plugins.loaded_plugins()  # sweep workers allow it too
    # another module of the same folder, not allowed: refused, not imported
    code, _, err = _cli(capsys, "check", "paper_one_link", "--allow-import", "allowed_pd",
                        *set_controller("other_pd:build"))
    assert code == 2 and "other_pd" not in sys.modules
    _one_line(err, ": controller.kind: ", "'other_pd' is not loaded", "--allow-import other_pd")


def test_a_module_loaded_by_plugin_may_be_named(tmp_path, capsys, monkeypatch):
    controller_plugin(tmp_path, "named_pd")
    monkeypatch.syspath_prepend(str(tmp_path))
    code, _, err = _cli(capsys, "run", "paper_one_link", "--plugin", "named_pd", *SHORT,
                        *set_controller("named_pd:build", fail_at=-1.0), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 0, err


def test_a_module_loaded_by_an_entry_point_may_be_named(tmp_path, capsys, monkeypatch):
    controller_plugin(tmp_path, "entry_pd")
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = EntryPoint("entry_pd_kind", "entry_pd:build", "blf_mujoco.controllers")
    monkeypatch.setattr(plugins, "entry_points", lambda group: [ep] if group == "blf_mujoco.controllers" else [])
    monkeypatch.setattr(plugins, "_ENTRY_POINTS_LOADED", False)
    code, _, err = _cli(capsys, "run", "paper_one_link", *SHORT, *set_controller("entry_pd:build", fail_at=-1.0),
                        "--out", str(tmp_path / "run"), "--quiet")
    assert code == 0, err


def test_sweep_workers_import_allowed_modules_and_a_failing_point_is_an_error_row(tmp_path, capsys, monkeypatch):
    from blf_mujoco import scenario

    controller_plugin(tmp_path, "sweep_pd", compute='raise RuntimeError("the plugin failed")')
    monkeypatch.syspath_prepend(str(tmp_path))  # the spawned workers get the same path
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'[sweep]\nname = "plugin"\nbase = {json.dumps(str(scenario.locate("paper_one_link")))}\n'
                     f'set = ["sim.t_end=0.05", "metrics.settle_time=0.01", \'controller={{kind="sweep_pd:build"}}\']\n'
                     f'[sweep.grid]\n"controller.fail_at" = [-1.0, 0.02]\n')
    code, _, err = _cli(capsys, "sweep", str(sweep), "--allow-import", "sweep_pd", "--workers", "1",
                        "--out", str(tmp_path / "out"), "--quiet")
    assert code == 0, err
    rows = {float(r["controller.fail_at"]): r for r in csv.DictReader((tmp_path / "out" / "results.csv").open())}
    assert rows[-1.0]["status"] == "ok"
    assert rows[0.02]["status"] == "error" and "RuntimeError: the plugin failed" in rows[0.02]["stop_reason"]


# ------------------------------------------------------------------ item 12: read-only inputs
@pytest.mark.parametrize("write", ["ref.yd[:] = 123.0", "q[:] = 1.0", "qd[0] = 1.0", "ref.yd_dot[0] = 0.0",
                                   "ref.yd_ddot += 1.0"])
def test_a_controller_cannot_write_its_inputs_in_compute(write, tmp_path, capsys):
    kind = f"writer_{zlib.crc32(write.encode())}"
    plugin = controller_plugin(tmp_path, kind, compute=write)
    out = tmp_path / "run"
    code, _, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT, *set_controller(kind),
                        "--out", str(out), "--quiet")
    assert code == 6, err
    m = _metrics(out)
    assert m["status"] == "error" and "ValueError" in m["stop_reason"] and "read-only" in m["stop_reason"]
    series = np.load(out / "timeseries.npz")
    assert not np.any(series["yd"] == 123.0) and not np.any(series["q"] == 1.0)


@pytest.mark.parametrize("where, write", [("reset", "ref.yd[:] = 123.0"), ("reset", "q[:] = 1.0"),
                                          ("build", "ctx.tau_d[:] = 1e9"), ("build", "ctx.b1[0] = 9.0"),
                                          ("build", "ctx.q_center += 1.0"), ("build", "ctx.b2 *= 2.0")])
def test_a_controller_cannot_write_its_inputs_in_reset_or_the_box(where, write, tmp_path, capsys):
    kind = f"box_writer_{zlib.crc32((where + write).encode())}"
    plugin = controller_plugin(tmp_path, kind, **{where: write})
    code, out, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT, *set_controller(kind),
                          "--out", str(tmp_path / "run"))
    assert code == 2 and out == ""
    _one_line(err, ": controller.kind: ", kind, "read-only")
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ item 13: SystemExit
@pytest.mark.parametrize("exit_arg", ["0", "'bye'", ""])
def test_systemexit_at_import_is_one_line(exit_arg, tmp_path, capsys):
    kind = f"exits_{len(exit_arg)}"
    plugin = controller_plugin(tmp_path, kind, top=f"raise SystemExit({exit_arg})")
    code, out, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), "--out", str(tmp_path / "run"))
    assert code == 2 and out == ""
    _one_line(err, f"error: --plugin {plugin}: cannot import: SystemExit")
    assert not (tmp_path / "run").exists()


def test_systemexit_in_compute_is_a_failed_run(tmp_path, capsys):
    plugin = controller_plugin(tmp_path, "exits_in_compute", compute="raise SystemExit(0)")
    out = tmp_path / "run"
    code, _, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT,
                        *set_controller("exits_in_compute"), "--out", str(out), "--quiet")
    assert code == 6, err
    m = _metrics(out)
    assert m["status"] == "error" and "'exits_in_compute'" in m["stop_reason"] and "SystemExit" in m["stop_reason"]


def test_systemexit_from_a_plugin_outside_compute_is_one_line(tmp_path, capsys):
    plugin = tmp_path / "exiting_reference.py"
    plugin.write_text("""from typing import Literal

from blf_mujoco.references import Sinusoid, register_reference
from blf_mujoco.schema import StrictModel


class P(StrictModel):
    kind: Literal["exiting_reference"] = "exiting_reference"


class Exiting(Sinusoid):
    def fill(self, k0, dt, yd, yd_dot, yd_ddot):
        raise SystemExit(0)


@register_reference("exiting_reference", P, "a sinusoid whose fill ends the interpreter")
def build(p, ctx):
    return Exiting([0.1] * ctx.n, [1.0] * ctx.n, [0.0] * ctx.n, [0.0] * ctx.n)
""")
    code, out, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), "--set",
                          'reference={kind="exiting_reference"}', *SHORT, "--out", str(tmp_path / "run"), "--quiet")
    assert code == 2 and out == ""
    _one_line(err, "SystemExit(0)", "plugin")
    assert not (tmp_path / "run").exists()


_REFERENCE_PLUGIN = """from typing import Literal

from blf_mujoco.references import Sinusoid, register_reference
from blf_mujoco.schema import StrictModel


class P(StrictModel):
    kind: Literal["{name}"] = "{name}"


@register_reference("{name}", P, "a sinusoid from a builder of the form ({args})")
def build(p, {args}):
    {body}
"""


@pytest.mark.parametrize("name,args,body,texts", [
    # the older form build(params, n): n is now a ReferenceContext, and the line says the new form
    ("old_form_reference", "n", "return Sinusoid([0.1] * n, [1.0] * n, [0.0] * n, [0.0] * n)",
     ("TypeError", "build(params, ctx), ctx a ReferenceContext: ctx.n joints")),
    ("raising_reference", "ctx", 'raise RuntimeError("no table\\nsecond line")', ("RuntimeError: no table",)),
    ("exiting_builder", "ctx", "raise SystemExit(3)", ("SystemExit: 3",)),
])
def test_a_reference_builder_that_raises_is_one_line_on_reference_kind(name, args, body, texts, tmp_path, capsys):
    plugin = tmp_path / f"{name}.py"
    plugin.write_text(_REFERENCE_PLUGIN.format(name=name, args=args, body=body))
    code, out, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), "--set",
                          f'reference={{kind="{name}"}}', *SHORT, "--out", str(tmp_path / "run"), "--quiet")
    assert code == 2 and out == ""
    line = _one_line(err, "reference.kind", f"the builder of reference '{name}' (--plugin {plugin}) raised", *texts)
    assert "second line" not in line
    assert not (tmp_path / "run").exists()


def test_keyboardinterrupt_in_compute_still_interrupts(tmp_path, capsys):
    plugin = controller_plugin(tmp_path, "interrupted_pd", compute="raise KeyboardInterrupt")
    code, _, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT,
                        *set_controller("interrupted_pd"), "--out", str(tmp_path / "run"), "--quiet")
    assert code == 130 and "interrupted" in err
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ item 15: plugin faults
_OTHER_PLUGIN = '''\
from typing import Literal

from blf_mujoco.approximators import register_approximator
from blf_mujoco.arms import register_model
from blf_mujoco.references import register_reference
from blf_mujoco.schema import StrictModel


class A(StrictModel):
    kind: Literal["{name}_approximator"] = "{name}_approximator"


class R(StrictModel):
    kind: Literal["{name}_reference"] = "{name}_reference"


@register_approximator("{name}_approximator", A, "returns {value}")
def build_approximator(p, ctx):
    return {value}


@register_reference("{name}_reference", R, "returns {value}")
def build_reference(p, ctx):
    return {value}


@register_model("{name}_model", "returns {value}")
def build_model(p):
    return {value}
'''


@pytest.mark.parametrize("value", ["'oops'", "None"])
@pytest.mark.parametrize("key", KEYS)
def test_a_factory_that_returns_no_component_is_one_line(key, value, tmp_path, capsys):
    name = f"returns_{'str' if value != 'None' else 'none'}_{key.replace('.', '_')}"
    if key == "controller.kind":
        plugin = controller_plugin(tmp_path, name, build=f"return {value}")
        kind = name
    else:
        plugin = tmp_path / f"{name}.py"
        plugin.write_text(_OTHER_PLUGIN.format(name=name, value=value))
        kind = f"{name}_{key.split('.')[-2] if key != 'model.name' else 'model'}"
    code, out, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), "--set", KEYS[key].format(kind),
                          "--out", str(tmp_path / "run"))
    assert code == 2 and out == ""
    _one_line(err, f": {key}: ", f"the builder of '{kind}'", "returned", "str 'oops'" if value != "None" else "None",
              "expected a ")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("init, text", [
    ('self.signals["x"] = np.zeros(3)', "signals['x'] is an array of float64 of shape (3,)"),
    ('self.signals["x"] = np.zeros(n, dtype=int)', "signals['x'] is an array of int64"),
    ('self.signals["x"] = [0.0] * n', "signals['x'] is list"),
    ('self.signals["q"] = np.zeros(n)', "signal name 'q'"),
    ('self.barriers["nope"] = 1.0', "barriers['nope'] names no signal"),
    ('self.barriers["e1"] = -1.0', "barriers['e1'] is float -1.0"),
    ('self.barriers["e1"] = np.ones(3)', "barriers['e1']"),
    ("self.signals = None", "signals is None"),
])
def test_a_signal_of_the_wrong_shape_is_refused_when_the_controller_is_built(init, text, tmp_path, capsys):
    kind = f"bad_signals_{zlib.crc32(init.encode())}"
    plugin = controller_plugin(tmp_path, kind, init=init)
    code, out, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *set_controller(kind),
                          "--out", str(tmp_path / "run"))
    assert code == 2 and out == ""
    _one_line(err, ": controller.kind: ", f"controller '{kind}'", text)
    assert not (tmp_path / "run").exists()


def test_an_exception_in_compute_ends_the_run_with_status_error_and_its_logs(tmp_path, capsys):
    from blf_mujoco import scenario

    plugin = controller_plugin(tmp_path, "raises_pd", compute='raise ValueError("bad gain\\nsecond line")')
    out = tmp_path / "run"
    code, stdout, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT,
                             *set_controller("raises_pd", fail_at=0.02), "--out", str(out))
    assert code == 6 and "Traceback" not in err
    assert {"metrics.json", "timeseries.npz", "scenario.toml"} <= {p.name for p in out.iterdir()}
    m = _metrics(out)
    assert m["status"] == "error" and "\n" not in m["stop_reason"]
    assert m["stop_reason"] == f"t = 0.0200 s: controller 'raises_pd' (--plugin {plugin}) raised ValueError: bad gain"
    assert m["steps"] == 20 and abs(m["t_end"] - 0.02) < 1e-12  # the steps before the failing one
    assert len(np.load(out / "timeseries.npz")["t"]) == 20
    assert "paper_one_link: error (t = 0.0200 s" in stdout
    scenario.load(out / "scenario.toml")  # reads back (with the plugin loaded)


def test_an_exception_at_the_first_step_keeps_empty_logs(tmp_path, capsys):
    plugin = controller_plugin(tmp_path, "raises_at_0", compute="raise ZeroDivisionError('at once')")
    out = tmp_path / "run"
    code, _, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT,
                        *set_controller("raises_at_0", fail_at=0.0), "--out", str(out), "--quiet")
    assert code == 6, err
    m = _metrics(out)
    assert m["status"] == "error" and m["steps"] == 0 and "ZeroDivisionError: at once" in m["stop_reason"]


def test_a_torque_of_the_wrong_shape_is_an_error_not_a_traceback(tmp_path, capsys):
    plugin = controller_plugin(tmp_path, "wide_tau", compute="tau[:] = np.zeros(3)")
    out = tmp_path / "run"
    code, _, err = _cli(capsys, "run", "paper_one_link", "--plugin", str(plugin), *SHORT,
                        *set_controller("wide_tau"), "--out", str(out), "--quiet")
    assert code == 6 and "Traceback" not in err
    assert "ValueError: could not broadcast" in _metrics(out)["stop_reason"]


def test_compare_goes_on_past_a_failing_controller(tmp_path, capsys):
    plugin = controller_plugin(tmp_path, "compare_raises", compute='raise RuntimeError("no")')
    out = tmp_path / "cmp"
    code, _, err = _cli(capsys, "compare", "paper_one_link", "--plugin", str(plugin), *SHORT, "--set",
                        'compare.mine={kind="compare_raises"}', "--controllers", "mine,pd", "--out", str(out), "--quiet")
    assert code == 0, err
    rows = {r["controller"]: r for r in csv.DictReader((out / "compare.csv").open())}
    assert rows["mine"]["status"] == "error" and "RuntimeError: no" in rows["mine"]["stop_reason"]
    assert rows["pd"]["status"] in ("ok", "breached")
