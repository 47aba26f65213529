"""``blf-mujoco compare``: several controllers on one scenario, the same metrics, one table.

    blf-mujoco compare SCENARIO [--controllers a,b,...] [--out DIR] [--set key=value ...]

Each name in ``--controllers`` is a preset, a ``[compare.<name>]`` table of the scenario, or any
registered controller kind with its defaults (:func:`blf_mujoco.presets.controller_table`; the
presets are listed in docs/compare.md). Everything else (model, plant, reference, initial state,
constraints, nominal model, seed, horizon) is the scenario's, identical for every entry: the same
draws for every controller (an initial state drawn with ``initial.random`` depends on the seed
alone; ``"feasible"``, which redraws per controller, is refused), and the same horizon: compare
sets ``sim.on_breakdown = "continue"`` (before your ``--set``), so that a controller whose law
breaks down (a barrier reached) goes on under its declared fallback and every entry is scored from
0 to t_end, with the breakdown time recorded. An entry whose law is undefined at the initial state
is recorded as ``outside_domain`` (no run), the others run.

Every entry is validated (and built) before the first one runs: invalid input stops with one line
naming the file and key (``compare.<name>.<key>`` for keys of a compare table) and writes nothing.
Outputs, in ``--out`` (default ``runs/<scenario.name>/compare``): ``compare.md``,
``compare.csv``, overlay plots (``compare_e1.png``, ``compare_tau.png``, ``compare_states.png``),
and per entry ``<name>/metrics.json``, ``<name>/scenario.toml`` (rerunnable with ``blf-mujoco
run``) and ``<name>/timeseries.npz`` (not with ``--no-series``).
"""

from __future__ import annotations

import csv
import datetime
import platform
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from blf_mujoco import controllers, metrics, presets, runner, scenario
from blf_mujoco.errors import OutsideDomain, ScenarioError
from blf_mujoco.outputs import write_atomic, write_json
from blf_mujoco.presets import COMPOSITE_BANDWIDTH, COMPOSITE_GAIN, PRESET_OMEGA, PRESET_ZETA  # noqa: F401
from blf_mujoco.schema import is_safe_name

DEFAULT_CONTROLLERS = ["blf_lwnn", "blf_rbf", "blf_none", "pd", "pd_gravity", "ctc_oracle"]
ONE_HORIZON = scenario.ONE_HORIZON


def load(path, overrides: list[str] | None = None) -> scenario.Scenario:
    """A scenario as compare reads it: :data:`ONE_HORIZON` first, then ``overrides``."""
    return scenario.load(path, [ONE_HORIZON, *(overrides or [])])


#: Columns of compare.csv, one row per (controller, joint). Empty cells: not applicable.
#: Failure kinds apart (docs/outputs.md): violations of the realised state, saturation of the
#: command (reported, not a failure), breakdown of the law (its time), divergence, rejection.
CSV_COLUMNS = [
    "controller", "kind", "approximator", "oracle", "status", "failed", "t_end", "joint",
    "rms_e1", "rms_e1_settled", "max_abs_e1", "max_abs_e1_settled",
    "violations_q", "violations_qd", "violation_max_excess_q", "violation_max_excess_qd",
    "violation_first_time_q", "violation_first_time_qd",
    "tau_demand_steps", "saturated_fraction", "saturation_max_excess", "max_abs_tau",
    "breakdown_time", "breakdown_steps",
    "min_margin_q", "min_margin_qd", "min_margin_tau",
    "barrier_violations_e1", "barrier_violations_e2", "barrier_violations_e3",
    "barrier_margin_e1", "barrier_margin_e2", "barrier_margin_e3",
    "rms_f_tilde_settled", "nmse_f_settled", "rms_f_tilde_eff_settled", "rms_f_u_tilde_settled",
    "neurons", "wall_time_s", "engine", "stop_reason",
]


@dataclass
class Entry:
    name: str
    scn: scenario.Scenario
    res: scenario.Resolved
    oracle: bool
    description: str
    outside: str | None = None  # why its law is undefined at the initial state (no run)
    engine: str = "python"  # the closed loop's engine (runner.engine_for), for the planned wall time


def _rekey(exc: ScenarioError, name: str, source: str) -> ScenarioError:
    key = exc.key
    if key == "controller" or key.startswith("controller."):
        key = f"compare.{name}" + key[len("controller"):]
    return ScenarioError(source, key, exc.message)


def refuse_unpaired(scn: scenario.Scenario) -> None:
    """``initial.random = "feasible"`` redraws per controller: refused where controllers are compared."""
    if scn.cfg.initial.random == "feasible":
        raise scn.error("initial.random", '"feasible" redraws the initial state per controller, so the '
                                          'controllers would start from different states: use "box" or '
                                          '"around_reference" (a draw outside a controller\'s domain is '
                                          'recorded as outside_domain for it)')


def entries(scn: scenario.Scenario, names: list[str]) -> list[Entry]:
    """Validate, resolve and build (then discard) every entry, so that bad input stops before any run."""
    res0 = scenario.resolve(scn)
    refuse_unpaired(scn)
    extra = scn.cfg.compare
    for key in extra:
        if not is_safe_name(key):
            raise scn.error(f"compare.{key}", "a compare name may contain only letters, digits, '_', '.', '-'")
    if not names:
        raise scn.error("", "--controllers: no controller named")
    if len(set(names)) != len(names):
        raise scn.error("", f"--controllers: a name appears twice in {','.join(names)}")
    out = []
    for name in names:
        table, what = presets.controller_table(name, scn, res0, extra, "compare")
        d = scn.to_dict()
        d["controller"] = table
        source = f"{scn.source} [compare {name}]"
        outside, engine = None, "python"
        try:
            sub = scenario.from_dict(d, source)
            res = scenario.resolve(sub)
            engine = runner.engine_for(runner.build(res))
        except OutsideDomain as exc:
            outside = exc.message
        except ScenarioError as exc:
            raise _rekey(exc, name, scn.source) from None
        centry = controllers.get_controller(table["kind"])
        out.append(Entry(name, sub, res, centry.oracle, what if name in presets.preset_names() else centry.description,
                         outside, engine))
    return out


# ------------------------------------------------------------------------------------------ output
def _num(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float) and not np.isfinite(v):
        return ""
    return f"{v:.6g}"


def rows(results: list[tuple[Entry, runner.RunResult | None]]) -> list[dict]:
    """One dict per (controller, joint), keys CSV_COLUMNS (an entry outside its domain: one row per
    joint with its status and the reason, no metrics)."""
    out = []
    for e, r in results:
        approx = e.res.controller.model_dump().get("approximator")
        for j, joint in enumerate(e.res.joint_names):
            row = dict.fromkeys(CSV_COLUMNS)
            row.update(controller=e.name, kind=e.res.controller.kind, approximator=approx["kind"] if approx else "",
                       oracle=e.oracle, joint=joint)
            if r is None:
                row.update(status="outside_domain", failed=None, stop_reason=e.outside, engine="")
                out.append(row)
                continue
            m = r.metrics

            def pj(key, m=m, j=j):
                v = m.get(key)
                return None if v is None else v[j]

            def pk(group, key, m=m, j=j):
                v = (m.get(group) or {}).get(key)
                return None if v is None else (v[j] if isinstance(v, list) else v)

            row.update({
                "status": m["status"], "failed": m["failed"], "t_end": m["t_end"],
                "rms_e1": pj("rms_e1"), "rms_e1_settled": pj("rms_e1_settled"),
                "max_abs_e1": pj("max_abs_e1"), "max_abs_e1_settled": pj("max_abs_e1_settled"),
                "violations_q": pk("violations", "q"), "violations_qd": pk("violations", "qd"),
                "violation_max_excess_q": pk("violation_max_excess", "q"),
                "violation_max_excess_qd": pk("violation_max_excess", "qd"),
                "violation_first_time_q": pk("violation_first_time", "q"),
                "violation_first_time_qd": pk("violation_first_time", "qd"),
                "tau_demand_steps": pj("saturation_steps"), "saturated_fraction": pj("saturated_fraction"),
                "saturation_max_excess": pj("saturation_max_excess"), "max_abs_tau": pj("max_abs_tau"),
                "breakdown_time": m["breakdown_time"], "breakdown_steps": m["breakdown_steps"],
                "rms_f_tilde_settled": pj("rms_f_tilde_settled"), "nmse_f_settled": pj("nmse_f_settled"),
                "rms_f_tilde_eff_settled": pj("rms_f_tilde_eff_settled"),
                "rms_f_u_tilde_settled": pj("rms_f_u_tilde_settled"),
                "neurons": m.get("neurons") if approx else None, "wall_time_s": m["wall_time_s"],
                "engine": m.get("engine", ""), "stop_reason": m["stop_reason"] or m.get("breakdown_reason") or "",
            })
            for c in ("q", "qd", "tau"):
                row[f"min_margin_{c}"] = pk("min_margin", c)
            for c in ("e1", "e2", "e3"):
                row[f"barrier_violations_{c}"] = pk("barrier_violations", c)
                row[f"barrier_margin_{c}"] = pk("barrier_min_margin", c)
            out.append(row)
    return out


def write_csv(table: list[dict], path: Path) -> Path:
    import io

    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS)
    w.writeheader()
    for row in table:
        w.writerow({k: _num(v) if not isinstance(v, str) else v for k, v in row.items()})
    return write_atomic(path, buf.getvalue())


def _md(v, fmt="{:.4g}") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return fmt.format(v)


def _triple(row, prefix, keys, fmt="{:.3g}") -> str:
    vals = [row[f"{prefix}_{k}"] for k in keys]
    if all(v is None for v in vals):
        return "-"
    return " / ".join(_md(v, fmt) for v in vals)


def markdown(scn: scenario.Scenario, results, table: list[dict], command: str, plots: list[Path]) -> str:
    res = results[0][0].res
    cfg = res.cfg
    lines = [
        f"# Comparison on `{cfg.scenario.name}`",
        "",
        f"Generated by `{command}` (source: `blf_mujoco/compare.py`); do not edit by hand.",
        f"Date {datetime.date.today().isoformat()}, MuJoCo {mujoco.__version__}, Python "
        f"{platform.python_version()}, {platform.machine()}.",
        "",
        f"Scenario `{scn.source}`: {cfg.scenario.description or '(no description)'}. Model "
        f"`{cfg.model.name}` ({res.n} joints), horizon {cfg.sim.t_end:g} s for every entry "
        f"(`sim.on_breakdown = \"{cfg.sim.on_breakdown}\"`), physics step "
        f"{cfg.sim.timestep:g} s, control period {res.control_dt:g} s, nominal mass scale "
        f"{cfg.nominal.mass_scale:g}; \"settled\" is t > {cfg.metrics.settle_time:g} s.",
        "",
        "| controller | kind | what |",
        "|---|---|---|",
    ]
    for e, _ in results:
        lines.append(f"| `{e.name}`{' (ORACLE)' if e.oracle else ''} | `{e.res.controller.kind}` | "
                     f"{e.description}: {_params(e)} |")
    lines += [
        "",
        "## Did the constraints hold?",
        "",
        "Each kind apart (docs/outputs.md): a *violation* is the realised state leaving the box, abs(q - q_center)",
        "> b1 or abs(q') > b2 (steps, largest excess, first time); *saturation* is a commanded torque beyond",
        "tau_d, which the motor clamps (the applied torque never leaves +-tau_d): reported, not a failure; a",
        "*breakdown* is the controller's law becoming undefined (a barrier reached) at the time given: the run",
        "went on under the controller's fallback. Failed: any violation, breakdown, divergence or rejection.",
        "",
        "| controller | joint | status | failed | violations q / q' (steps) | largest excess q (rad) / q' (rad/s) | "
        "first violation (s) | commands beyond tau_d (steps) | largest excess (N m) | breakdown at (s) | "
        "min margin q / q' / tau |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        label = f"`{r['controller']}`" + (" (ORACLE)" if r["oracle"] else "")
        first = [v for v in (r["violation_first_time_q"], r["violation_first_time_qd"]) if v is not None]
        lines.append(" | ".join([
            f"| {label}", r["joint"], r["status"], _md(r["failed"]),
            _pair(r, "violations_q", "violations_qd", "{}"),
            _pair(r, "violation_max_excess_q", "violation_max_excess_qd", "{:.3g}"),
            _md(min(first), "{:.3f}") if first else "-", _md(r["tau_demand_steps"]),
            _md(r["saturation_max_excess"], "{:.3g}"), _md(r["breakdown_time"], "{:.3f}"),
            _triple(r, "min_margin", ("q", "qd", "tau"))]) + " |")
    lines += [
        "",
        "## Tracking and learning",
        "",
        "| controller | joint | status | rms e1 (rad) | rms e1 settled (rad) | max abs e1 (rad) | "
        "max abs e1 settled (rad) | rms f - f_hat settled (rad/s^2) | rms f - f_hat + M^-1 e3 settled | "
        "neurons | wall time (s) | engine |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        label = f"`{r['controller']}`" + (" (ORACLE)" if r["oracle"] else "")
        lines.append(" | ".join([
            f"| {label}", r["joint"], r["status"], _md(r["rms_e1"]), _md(r["rms_e1_settled"]),
            _md(r["max_abs_e1"]), _md(r["max_abs_e1_settled"]), _md(r["rms_f_tilde_settled"]),
            _md(r["rms_f_tilde_eff_settled"]), _md(r["neurons"]), _md(r["wall_time_s"], "{:.2f}"), r["engine"]]) + " |")
    blf = [r for r in table if r["barrier_violations_e1"] is not None]
    if blf:
        lines += [
            "",
            "## The BLF law's own barriers",
            "",
            "The controller's internals, not a failure of their own (reaching e1's or e2's is the breakdown above):",
            "steps with abs(e) >= k and the smallest margin 1 - abs(e)/k.",
            "",
            "| controller | joint | barrier reached e1 / e2 / e3 (steps) | barrier margin e1 / e2 / e3 |",
            "|---|---|---|---|",
        ]
        for r in blf:
            lines.append(f"| `{r['controller']}` | {r['joint']} | "
                         f"{_triple(r, 'barrier_violations', ('e1', 'e2', 'e3'), '{}')} | "
                         f"{_triple(r, 'barrier_margin', ('e1', 'e2', 'e3'))} |")
    why = [(e.name, r.metrics.get("breakdown_reason") or r.metrics["stop_reason"]) for e, r in results
           if r is not None and (r.metrics.get("breakdown_reason") or r.metrics["stop_reason"])]
    why += [(e.name, f"outside its domain at t = 0: {e.outside}") for e, r in results if r is None]
    if why:
        lines += ["", "Breakdowns, early ends and entries that could not start:", ""] + [f"- `{n}`: {s}" for n, s in why]
    lines += [
        "",
        "Notes: `ctc_oracle` uses the plant's exact model, which no real controller has: it bounds what",
        "model-based control could do and is not a competitor. Wall times compare engines only where the",
        "engine column agrees (the BLF law with `none` or `lwnn` runs compiled by default; set",
        "`--set sim.engine=python` to time every entry in the same engine). Per-entry metrics and resolved",
        "scenarios (rerunnable with `blf-mujoco run`) are in the sub-folders.",
        "",
        "## Plots",
        "",
    ]
    for p in plots:
        lines.append(f"![{p.stem}]({p.name})")
        lines.append("")
    return "\n".join(lines)


def _pair(row, a: str, b: str, fmt: str) -> str:
    if row[a] is None and row[b] is None:
        return "-"
    return f"{_md(row[a], fmt)} / {_md(row[b], fmt)}"


def _params(e: Entry) -> str:
    d = e.res.controller.model_dump(mode="python")
    d.pop("kind", None)
    parts = []
    for k, v in d.items():
        if isinstance(v, dict):
            inner = ", ".join(f"{ik} = {_short(iv)}" for ik, iv in v.items() if iv is not None)
            parts.append(f"{k} = {{{inner}}}")
        elif v is not None:
            parts.append(f"{k} = {_short(v)}")
    return ", ".join(parts)


def _short(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def run(scn: scenario.Scenario, names: list[str], out_dir: Path, command: str,
        progress=None, series: bool = True, before_runs=None) -> tuple[list[tuple[Entry, runner.RunResult]], list[Path]]:
    """Run every entry on the scenario; write the table, the plots and each entry's outputs
    (``series=False``: metrics.json and scenario.toml only, no timeseries.npz) into ``out_dir``,
    whole (staged and renamed into place, :mod:`blf_mujoco.outputs`). ``before_runs(entries)`` is
    called once every entry is validated, before anything runs or is written (it may raise)."""

    from blf_mujoco.outputs import RunFolder

    ents = entries(scn, names)
    if before_runs is not None:
        before_runs(ents)
    folder = RunFolder(out_dir, scn.source, kind="compare")  # checked before any run; written whole at the end
    with folder.writing() as staging:
        results = []
        for e in ents:
            if progress is not None:
                progress(e.name)
            results.append((e, None if e.outside else runner.simulate(runner.build(e.res))))
        _write(scn, ents, results, staging, command, series)
    written = sorted(p for p in Path(out_dir).rglob("*") if p.is_file())
    return results, written


def _write(scn, ents, results, out_dir: Path, command: str, series: bool) -> None:
    from blf_mujoco import plots

    for e, r in results:
        d = out_dir / e.name
        if r is None:
            d.mkdir(parents=True, exist_ok=True)
            write_json(d / "outside_domain.json", {"status": "outside_domain", "error": e.outside})
        elif series:
            runner.write_outputs(r, e.res, d, plots=False)
        else:
            d.mkdir(parents=True, exist_ok=True)
            write_json(d / "metrics.json", metrics.jsonable(r.metrics))
        if r is None or not series:
            from blf_mujoco.plugins import loaded_plugins

            write_atomic(d / "scenario.toml", f"# resolved from {e.res.scenario.source}\n"
                         + scenario.needs_line(loaded_plugins()) + scenario.to_toml(e.res.to_dict()))
    table = rows(results)
    write_csv(table, out_dir / "compare.csv")
    ran = [(e, r) for e, r in results if r is not None]
    figs = plots.overlay({e.name: r.series for e, r in ran}, ents[0].res, out_dir,
                         oracle={e.name for e, _ in ran if e.oracle},
                         k1=_k1([e for e, _ in ran])) if ran else []
    write_atomic(out_dir / "compare.md", markdown(scn, results, table, command, figs) + "\n")


def _k1(ents: list[Entry]):
    """The barrier k1 to draw on the e1 overlay: the BLF entries' own, if they all agree."""
    ks = {tuple(e.res.controller.k1) for e in ents if getattr(e.res.controller, "k1", None) is not None}
    return np.array(ks.pop()) if len(ks) == 1 else None
