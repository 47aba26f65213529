"""``blf-mujoco benchmark``: arms x conditions x controllers x seeds, compared like with like.

    blf-mujoco benchmark [SUITE] [--out DIR] [--docs PAGE.md] [--workers N] [--yes]
                         [--executor local|dask --address tcp://...]

A suite file (TOML; shipped ones in ``scenarios/benchmarks/``, found by name: ``default``,
``quick``) has one table, ``[benchmark]``, validated strictly (docs/benchmark.md documents every key):

    [benchmark]
    name = "quick"
    arms = ["paper_one_link", "two_link_sine"]     # shipped scenario names (or paths, relative to the suite)
    controllers = ["blf_lwnn", "pd", "ctc", "sat_pd"]  # presets, [benchmark.compare.<name>] tables or kinds
    seeds = 30                                     # per random condition; a deterministic one runs once
    reference = "blf_lwnn"                         # what the paired tests compare every controller with
    set = ["sim.t_end=2"]                          # overrides for every run
    [benchmark.arm_set]                            # overrides for one arm's runs
    paper_one_link = ["sim.t_end=3"]
    [benchmark.compare.sat_pd]                     # a controller table (as a scenario's [compare.<name>])
    kind = "sat_pd"
    kp = 50.0
    [benchmark.conditions.random_init]
    set = ['initial.random="around_reference"', "initial.spread_q=0.1"]
    [benchmark.conditions.position]
    bind = "position"                              # the reference brought to level x b1 (binding.py)
    level = 0.97

The rules that make the comparison fair (docs/benchmark.md):

- **One horizon**: every run is scored from 0 to t_end (``sim.on_breakdown = "continue"``, put
  before the suite's overrides): a controller whose law breaks down goes on under its fallback,
  and its breakdown time is recorded.
- **Paired draws**: every random draw of a run (initial state, sensor noise, disturbances, plant
  perturbation) depends on (arm, condition, seed) alone: the scenario's seed and its streams, never
  the controller. A draw outside a controller's domain is ``outside_domain`` for it, never redrawn
  (``initial.random = "feasible"``, which redraws per controller, is refused).
- **Failure kinds apart**: failed = a violation of the realised state, a breakdown, a divergence or
  a rejection; saturation of the command is reported, not a failure.
- **Intervals and paired tests**: k/N with the Clopper-Pearson 95 % interval, the median rms e1
  with a bootstrap interval, CVaR 0.5 over seeds, and per controller against ``reference`` a
  Wilcoxon signed-rank test on rms e1 and an exact McNemar test on failures, Holm-adjusted within
  each arm and condition (:mod:`blf_mujoco.stats`). Raw rms is never pooled across arms.
- **Conditions that bind** (``bind``): the reference or the plant adjusted per arm so that the
  exact-model computed torque comes within ``level`` of one bound (:mod:`blf_mujoco.binding`); each
  condition's heading reports how close the reference and ``ctc_oracle`` come to each bound.

The runs go through :mod:`blf_mujoco.batch` (the folder, its lock, resume by fingerprint, local or
Dask executors). Outputs in DIR (default ``runs/benchmarks/<name>``): ``results.csv`` (one row per
run, with ``arm``, ``condition``, ``seed``, ``controller``), ``cells.csv`` (one row per condition,
arm and controller), ``summary.json``, ``benchmark.md`` and ``figures/``; ``--docs PAGE`` writes the
page there too (its figures beside it, in ``PAGE_figures/``).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from blf_mujoco import batch, outputs, presets, shipped, stats, sweep
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.schema import SafeName, StrictModel, validate_table

#: The shipped suites (package data): ``blf-mujoco benchmark NAME`` finds ``NAME.toml`` here.
SUITES_DIR = shipped.SUITES_DIR
#: The level of each binding kind by default (a fraction of its bound).
DEFAULT_LEVEL = {"position": 0.97, "speed": 0.97, "torque": 1.0, "infeasible": 1.1}


class ConditionCfg(StrictModel):
    description: str = ""
    set: list[str] = Field(default_factory=list)  # --set overrides of this condition
    seeds: int | None = Field(default=None, ge=1)  # this condition's seeds (default: the suite's) if it is random
    arm_set: dict[str, list[str]] = Field(default_factory=dict)  # this condition's overrides for one arm
    bind: Literal["position", "speed", "torque", "infeasible"] | None = None  # blf_mujoco/binding.py
    level: float | None = Field(default=None, gt=0, le=2)  # of the bound (default: DEFAULT_LEVEL)


class BenchmarkCfg(StrictModel):
    name: SafeName
    description: str = ""
    arms: list[str] = Field(min_length=1)
    controllers: list[str] = Field(min_length=1)
    conditions: dict[str, ConditionCfg] = Field(min_length=1)
    seeds: int = Field(default=30, ge=1)
    reference: str = "blf_lwnn"
    set: list[str] = Field(default_factory=list)
    arm_set: dict[str, list[str]] = Field(default_factory=dict)
    compare: dict[str, dict[str, Any]] = Field(default_factory=dict)


class BenchmarkFile(StrictModel):
    benchmark: BenchmarkCfg


def locate(name_or_path: str | Path) -> Path:
    """A suite argument as a file: an existing path, else a shipped suite by name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name[:-5] if p.name.endswith(".toml") else p.name
    shipped = SUITES_DIR / f"{stem}.toml"
    return shipped if str(p.parent) in ("", ".") and shipped.is_file() else p


def shipped_suites() -> list[str]:
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


def load(path: str | Path) -> tuple[BenchmarkCfg, Path, dict[str, Path]]:
    """Read and validate a suite; returns the config, its path and each arm's scenario file."""
    from blf_mujoco import scenario as scn_mod
    from blf_mujoco.schema import is_safe_name

    path = locate(path)
    source = str(path)
    if not path.is_file():
        raise ScenarioError(source, "", f"no such suite file (shipped suites: {', '.join(shipped_suites())})")
    table = scn_mod.read_toml(path, source)
    try:
        cfg = validate_table(BenchmarkFile, table, "").benchmark
    except ConfigValueError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None
    arms: dict[str, Path] = {}
    for i, arm in enumerate(cfg.arms):
        rel = path.parent / arm
        f = rel if rel.is_file() else scn_mod.locate(arm)
        if not Path(f).is_file():
            raise ScenarioError(source, f"benchmark.arms[{i}]", f"no such scenario: {arm!r} (shipped: "
                                f"{', '.join(s for s in scn_mod.shipped_scenarios() if '/' not in s)})")
        if arm in arms:
            raise ScenarioError(source, f"benchmark.arms[{i}]", f"{arm!r} appears twice")
        arms[arm] = Path(f).resolve()
    for key in cfg.arm_set:
        if key not in arms:
            raise ScenarioError(source, f"benchmark.arm_set.{key}", "not one of benchmark.arms")
    for cname, cond in cfg.conditions.items():
        if not is_safe_name(cname):
            raise ScenarioError(source, f"benchmark.conditions.{cname}",
                                "a condition name may contain only letters, digits, '_', '.', '-'")
        for key in cond.arm_set:
            if key not in arms:
                raise ScenarioError(source, f"benchmark.conditions.{cname}.arm_set.{key}", "not one of benchmark.arms")
    for name in cfg.compare:
        if not is_safe_name(name):
            raise ScenarioError(source, f"benchmark.compare.{name}",
                                "a controller name may contain only letters, digits, '_', '.', '-'")
        if "kind" not in cfg.compare[name] and name not in presets.preset_names():
            raise ScenarioError(source, f"benchmark.compare.{name}", "missing required key: kind (not a preset)")
    if len(set(cfg.controllers)) != len(cfg.controllers):
        raise ScenarioError(source, "benchmark.controllers", "a controller appears twice")
    if cfg.reference not in cfg.controllers and "reference" in table.get("benchmark", {}):
        raise ScenarioError(source, "benchmark.reference", f"{cfg.reference!r} is not one of benchmark.controllers")
    return cfg, path, arms


# ------------------------------------------------------------------------------------ planning
@dataclass
class Cell:
    """One (condition, arm): its overrides (binding included), whether its world is random, the
    seeds it runs, and how close its reference comes to each bound."""

    condition: str
    arm: str
    arm_file: Path
    overrides: list[str]
    random: bool
    seeds: range
    activity: dict[str, float] = field(default_factory=dict)


def is_random(res) -> bool:
    """Whether a resolved scenario draws anything from its seed: an initial state, a plant
    perturbation, sensor noise or white-noise disturbances (else every seed is the same run)."""
    c = res.cfg
    noise = any(np.any(np.asarray(v, float) > 0) for v in (c.sensor.q_noise, c.sensor.qd_noise))
    plant = any(getattr(c.plant.random, k) is not None for k in ("mass_scale", "damping_add", "payload_mass"))
    white = any(d.kind == "white" for d in c.disturbances)
    return c.initial.random != "none" or noise or plant or white


def _base_overrides(cfg: BenchmarkCfg, cname: str, arm: str) -> list[str]:
    from blf_mujoco.scenario import ONE_HORIZON

    cond = cfg.conditions[cname]
    return [ONE_HORIZON, *cfg.set, *cfg.arm_set.get(arm, []), *cond.set, *cond.arm_set.get(arm, [])]


def _where(cfg: BenchmarkCfg, cname: str, arm: str, key: str) -> str:
    """The suite key whose override names ``key``."""
    cond = cfg.conditions[cname]
    for where, ov in ((f"benchmark.conditions.{cname}.arm_set.{arm}", cond.arm_set.get(arm, [])),
                      (f"benchmark.conditions.{cname}.set", cond.set), (f"benchmark.arm_set.{arm}", cfg.arm_set.get(arm, [])),
                      ("benchmark.set", cfg.set)):
        if any(o.split("=", 1)[0].strip() == key for o in ov):
            return where
    return "benchmark.set"


def plan_cells(cfg: BenchmarkCfg, source: str, arms: dict[str, Path]) -> list[Cell]:
    """Every (condition, arm) of the suite, planned before anything is written: its overrides
    (with a binding's), its randomness and seeds. A key that no scenario has, a binding that cannot
    bind, or an unpaired initial draw are errors of the suite (one line)."""
    from blf_mujoco import binding, compare
    from blf_mujoco import scenario as scn_mod

    cells = []
    for cname, cond in cfg.conditions.items():
        for arm, arm_file in arms.items():
            ov = _base_overrides(cfg, cname, arm)
            try:
                scn = scn_mod.load(arm_file, ov)
                res = scn_mod.resolve(scn)
                compare.refuse_unpaired(scn)
            except ScenarioError as exc:
                keys = [o.split("=", 1)[0].strip() for o in ov]
                bad = sweep._scenario_key_error(exc, keys)
                if bad is not None:
                    raise ScenarioError(source, _where(cfg, cname, arm, bad), f"{bad}: not a key of the scenario "
                                        f"({exc.key}: {exc.message})") from None
                raise ScenarioError(source, f"benchmark.conditions.{cname}", f"on {arm}: {exc}") from None
            if cond.bind is not None:
                level = cond.level if cond.level is not None else DEFAULT_LEVEL[cond.bind]
                try:
                    ov = ov + binding.bind(res, cond.bind, level, f"benchmark.conditions.{cname}.bind")
                except ConfigValueError as exc:
                    raise ScenarioError(source, exc.key, f"on {arm}: {exc.message}") from None
                try:
                    res = scn_mod.resolve(scn_mod.load(arm_file, ov))
                except ScenarioError as exc:
                    raise ScenarioError(source, f"benchmark.conditions.{cname}.bind", f"on {arm}: {exc}") from None
            random = is_random(res)
            seeds = range(cond.seeds or cfg.seeds) if random else range(1)
            cells.append(Cell(cname, arm, arm_file, ov, random, seeds, binding.activity(res)))
    return cells


def count(cells: list[Cell], cfg: BenchmarkCfg) -> int:
    return sum(len(c.seeds) for c in cells) * len(cfg.controllers)


def _compose(cfg: BenchmarkCfg, cell: Cell, seed: int, controller: str):
    """The scenario of one run: the cell's arm with its overrides and seed, its controller the one
    ``controller`` names (:func:`blf_mujoco.presets.controller_table`)."""
    from blf_mujoco import scenario as scn_mod

    scn = scn_mod.load(cell.arm_file, cell.overrides + [f"scenario.seed={seed}"])
    res0 = scn_mod.resolve(scn)
    tables = {**scn.cfg.compare, **cfg.compare}
    table, _ = presets.controller_table(controller, scn, res0, tables, "benchmark.compare")
    d = scn.to_dict()
    d["controller"] = table
    return scn_mod.from_dict(d, f"{scn.source} [benchmark {controller}]")


def iter_items(cfg: BenchmarkCfg, cells: list[Cell]) -> Iterator[tuple[dict, Cell]]:
    """Every run, in the suite's order: its label (arm, condition, controller, seed) and its cell."""
    for cell in cells:
        for seed in cell.seeds:
            for ctrl in cfg.controllers:
                yield {"arm": cell.arm, "condition": cell.condition, "controller": ctrl, "seed": seed}, cell


def check_controllers(cfg: BenchmarkCfg, source: str, cells: list[Cell]) -> None:
    """Every controller names something on every arm (the first cell of each arm is composed)."""
    seen = set()
    for cell in cells:
        if cell.arm in seen:
            continue
        seen.add(cell.arm)
        for i, ctrl in enumerate(cfg.controllers):
            try:
                _compose(cfg, cell, cell.seeds[0], ctrl)
            except ScenarioError as exc:
                if exc.key.startswith("benchmark.compare") or exc.key == "" or "--controllers" in exc.message:
                    raise ScenarioError(source, f"benchmark.controllers[{i}]", f"{ctrl!r} on {cell.arm}: "
                                        f"{exc.message}") from None


# ------------------------------------------------------------------------------------- running
def _row(p, result: dict) -> dict:
    r = sweep.row(p.label, p.key, result)
    m = result.get("metrics")
    if m is not None:
        r["time_per_step_s"] = m["wall_time_s"] / m["steps"] if m.get("steps") else None
        r["q0"] = json.dumps(m.get("q0"))
        r["qd0"] = json.dumps(m.get("qd0"))
    return r


def run_benchmark(path: str | Path, out: Path | None = None, executor: str = "local",
                  workers: int | None = None, address: str | None = None, progress: bool = True,
                  command: str | None = None, docs: Path | None = None, yes: bool = False) -> dict:
    """Run (or resume) a suite; returns its summary (``cells``: one dict per condition, arm,
    controller). Writes results.csv, cells.csv, summary.json, benchmark.md and figures/ into ``out``."""
    from blf_mujoco import runner
    from blf_mujoco import scenario as scn_mod

    cfg, spath, arms = load(path)
    source = str(spath)
    batch.check_workers(workers, yes)
    if docs is not None:
        outputs.check_output_file(Path(docs), "--docs", source, "benchmark", inputs=[spath, *arms.values()])
    cells = plan_cells(cfg, source, arms)
    n_runs = count(cells, cfg)
    batch.check_size(n_runs, yes, "runs (conditions x arms x seeds x controllers)", source, "benchmark.seeds")
    check_controllers(cfg, source, cells)
    out = Path(out) if out is not None else Path("runs") / "benchmarks" / cfg.name
    ex = batch.Executor(executor, workers, address, allow_more=yes)
    fh = None
    t0 = time.perf_counter()
    rows: list[dict] = []
    try:
        outputs.claim_folder(out, "benchmark", cfg.name, source)
        fh = batch.lock(out)
        batch.cleanup(out)
        b = batch.Batch(out, "benchmark", cfg.name, source, _row, label_in_key=True)
        if progress:
            est = []
            for cell in cells[: len(arms)]:
                for ctrl in cfg.controllers:
                    try:
                        est.append(runner.expected_seconds(scn_mod.resolve(_compose(cfg, cell, 0, ctrl))))
                    except ScenarioError:
                        pass
            print(f"{cfg.name}: " + batch.describe(n_runs, float(np.mean(est)) if est else None,
                                                   ex.workers if executor == "local" else 1), file=sys.stderr)

        def prepared() -> Iterator[batch.Prepared]:
            for i, (label, cell) in enumerate(iter_items(cfg, cells)):
                try:
                    sub = _compose(cfg, cell, label["seed"], label["controller"])
                except ScenarioError as exc:
                    yield b.prepare(i, label, exc, source)
                    continue
                yield b.prepare(i, label, sub, source)

        bar = sweep._bar(progress, cfg.name, n_runs)

        def on_row(r: dict) -> None:
            rows.append(r)
            if bar is not None:
                bar.update(1)

        try:
            b.run(prepared(), ex, on_row)
        finally:
            if bar is not None:
                bar.close()
    finally:
        ex.close()
        if fh is not None:
            fh.close()
    c = b.counts
    table = cell_table(rows, cfg, cells)
    _write_cells(table, out / "cells.csv")
    wall = time.perf_counter() - t0
    summary = {"name": cfg.name, "suite": str(spath), "runs": len(rows), "resumed": c.resumed, "ran": c.ran,
               "stale": c.stale, "stale_reasons": dict(c.stale_reasons), "wall_s": wall,
               "workers": ex.workers if executor == "local" else None, "cells": table,
               "conditions": [{"condition": x.condition, "arm": x.arm, "random": x.random, "seeds": len(x.seeds),
                               "activity": x.activity} for x in cells]}
    outputs.write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    cmd = command or f"blf-mujoco benchmark {path}"
    figs = _figures(out / "figures", rows, cfg, table)
    outputs.write_atomic(out / "benchmark.md", markdown(cfg, spath, summary, cmd, cells, "figures"))
    if docs is not None:
        docs = Path(docs)
        docs.parent.mkdir(parents=True, exist_ok=True)
        fig_dir = docs.parent / f"{docs.stem}_figures"
        folder = outputs.RunFolder(fig_dir, source, what="--docs", kind="figures")
        with folder.writing() as staging:
            for f in figs:
                outputs.write_atomic(staging / f.name, f.read_bytes())
        outputs.write_atomic(docs, markdown(cfg, spath, summary, cmd, cells, fig_dir.name))
    return summary


# ------------------------------------------------------------------------------------- tables
def _num(v) -> float | None:
    if v is None or v == "":
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _failed(r: dict) -> bool:
    return r["status"] not in ("ok",) + batch.NO_METRICS


def _cell(rs: list[dict], ref: list[dict] | None) -> dict:
    """The statistics of one (condition, arm, controller) over its seeds (and, with ``ref``, the
    reference controller's rows of the same cell: the paired tests)."""
    valid = [r for r in rs if r["status"] not in batch.NO_METRICS]
    k = sum(_failed(r) for r in valid)
    fr = stats.rate(k, len(valid))
    rms = [_num(r.get("rms_e1")) for r in valid]
    med = stats.median_ci(rms)
    c: dict[str, Any] = {
        "runs": len(rs), "valid": len(valid), "failed": k,
        "invalid": sum(r["status"] == "invalid" for r in rs),
        "outside_domain": sum(r["status"] == "outside_domain" for r in rs),
        "errors": sum(r["status"] == "failed" for r in rs),
        "failure_rate": fr[0], "failure_low": fr[1], "failure_high": fr[2],
        **{s: sum(r["status"] == s for r in valid) for s in ("violated", "breakdown", "diverged", "rejected", "error")},
        "rms_e1_median": med[0], "rms_e1_low": med[1], "rms_e1_high": med[2],
        "rms_e1_cvar50": stats.cvar(rms),
        "rms_e1_normalised_median": stats.median_ci([_num(r.get("rms_e1_normalised")) for r in valid])[0],
    }
    for key in ("q", "qd", "tau"):
        vals = [v for r in valid if (v := _num(r.get(f"min_margin_{key}"))) is not None]
        c[f"min_margin_{key}"] = min(vals) if vals else None
    sat = [v for r in valid if (v := _num(r.get("saturated_fraction"))) is not None]
    c["saturated_fraction"] = float(np.mean(sat)) if sat else None
    tps = [v for r in valid if (v := _num(r.get("time_per_step_s"))) is not None]
    c["time_per_step_us"] = float(np.median(tps)) * 1e6 if tps else None
    c.update(delta_rms_e1=None, p_rms=None, only_this_failed=None, only_reference_failed=None, p_failures=None,
             pairs=0)
    if ref is not None:
        mine = {r["seed"]: r for r in valid}
        theirs = {r["seed"]: r for r in ref if r["status"] not in batch.NO_METRICS}
        seeds = sorted(set(mine) & set(theirs))
        c["pairs"] = len(seeds)
        if seeds:
            a = [_num(mine[s].get("rms_e1")) for s in seeds]
            bb = [_num(theirs[s].get("rms_e1")) for s in seeds]
            ok = [(x, y) for x, y in zip(a, bb) if x is not None and y is not None]
            c["delta_rms_e1"], c["p_rms"] = stats.wilcoxon([x for x, _ in ok], [y for _, y in ok]) if ok else (None, None)
            c["only_this_failed"], c["only_reference_failed"], c["p_failures"] = stats.mcnemar(
                [_failed(mine[s]) for s in seeds], [_failed(theirs[s]) for s in seeds])
    return c


def cell_table(rows: list[dict], cfg: BenchmarkCfg, cells: list[Cell]) -> list[dict]:
    """One entry per (condition, arm, controller) and per (condition, controller) with arm
    ``all`` (failure counts and normalised tracking only), with Holm-adjusted paired tests."""
    by: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        by[(r["condition"], r["arm"], r["controller"])].append(r)
    out = []
    for cname in cfg.conditions:
        for arm in cfg.arms:
            group = []
            for ctrl in cfg.controllers:
                ref = by.get((cname, arm, cfg.reference)) if ctrl != cfg.reference and cfg.reference in cfg.controllers \
                    else None
                c = {"condition": cname, "arm": arm, "controller": ctrl, **_cell(by.get((cname, arm, ctrl), []), ref)}
                group.append(c)
            for key in ("p_rms", "p_failures"):
                for c, adj in zip(group, stats.holm([c[key] for c in group])):
                    c[f"{key}_holm"] = adj
            out += group
        for ctrl in cfg.controllers:  # pooled over arms: counts and normalised figures only
            rs = [r for arm in cfg.arms for r in by.get((cname, arm, ctrl), [])]
            valid = [r for r in rs if r["status"] not in batch.NO_METRICS]
            k = sum(_failed(r) for r in valid)
            fr = stats.rate(k, len(valid))
            out.append({"condition": cname, "arm": "all", "controller": ctrl, "runs": len(rs), "valid": len(valid),
                        "failed": k, "outside_domain": sum(r["status"] == "outside_domain" for r in rs),
                        "failure_rate": fr[0], "failure_low": fr[1], "failure_high": fr[2],
                        "rms_e1_normalised_median": stats.median_ci(
                            [_num(r.get("rms_e1_normalised")) for r in valid])[0]})
    return out


def _write_cells(table: list[dict], path: Path) -> None:
    import csv
    import io

    keys: dict[str, None] = {}
    for c in table:
        for k in c:
            keys.setdefault(k, None)
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(keys))
    w.writeheader()
    for c in table:
        w.writerow({k: "" if v is None else (f"{v:.6g}" if isinstance(v, float) else v) for k, v in c.items()})
    outputs.write_atomic(path, buf.getvalue())


def _f(v, fmt="{:.3g}") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    return fmt.format(v)


def versions() -> dict[str, str]:
    import mujoco
    import scipy

    from blf_mujoco import __version__

    return {"blf_mujoco": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "scipy": scipy.__version__, "python": platform.python_version()}


def _rate_cell(c: dict) -> str:
    if not c.get("valid"):
        return "-" if not c.get("outside_domain") else f"outside domain {c['outside_domain']}/{c['runs']}"
    text = stats.percent((c["failure_rate"], c["failure_low"], c["failure_high"]), c["failed"], c["valid"])
    if c.get("outside_domain"):
        text += f", +{c['outside_domain']} outside domain"
    return text


def _significant(c: dict) -> str:
    marks = []
    if c.get("p_failures_holm") is not None and c["p_failures_holm"] < stats.ALPHA:
        marks.append("F")
    if c.get("p_rms_holm") is not None and c["p_rms_holm"] < stats.ALPHA:
        marks.append("E")
    return (" **" + "".join(marks) + "**") if marks else ""


def markdown(cfg: BenchmarkCfg, spath: Path, summary: dict, command: str, cells: list[Cell], figdir: str) -> str:
    v = versions()
    table = summary["cells"]
    get = {(c["condition"], c["arm"], c["controller"]): c for c in table}
    ref = cfg.reference if cfg.reference in cfg.controllers else None
    n_random = [c for c in cells if c.random]
    seeds = sorted({len(c.seeds) for c in n_random})
    lines = [
        f"# Benchmark `{cfg.name}`", "",
        f"Generated by `{command}` (source: `blf_mujoco/benchmark.py`, suite `{spath.name}`); do not edit by hand.",
        f"Date {datetime.date.today().isoformat()}; blf_mujoco {v['blf_mujoco']}, MuJoCo {v['mujoco']}, "
        f"NumPy {v['numpy']}, SciPy {v['scipy']}, Python {v['python']} ({platform.machine()}, {os.cpu_count()} cores). "
        f"{summary['runs']} runs ({summary['ran']} run now, {summary['resumed']} resumed) in "
        f"{summary['wall_s'] / 60:.1f} min wall on {summary.get('workers') or '?'} worker(s).", "",
        cfg.description or "", "",
        f"Arms: {', '.join(f'`{a}`' for a in cfg.arms)}. Controllers: {', '.join(f'`{c}`' for c in cfg.controllers)}"
        + (f"; the paired tests compare each with `{ref}`" if ref else "") + ". Overrides for every run: "
        + (", ".join(f"`{s}`" for s in cfg.set) or "none")
        + "".join(f"; `{a}`: {', '.join(f'`{s}`' for s in ov)}" for a, ov in cfg.arm_set.items()) + ".", "",
        "How to read it:",
        "",
        "- **One horizon**: every run is scored from 0 to t_end (`sim.on_breakdown = \"continue\"`): a law that",
        "  breaks down (a barrier reached) goes on under its declared fallback and counts as failed.",
        f"- **Paired draws**: the random conditions run {', '.join(map(str, seeds)) or '-'} seeds; every draw (initial state,",
        "  noise, disturbance, plant perturbation) depends on (arm, condition, seed) alone, so each controller meets",
        "  the same worlds; a draw where a controller's law is undefined at t = 0 is counted *outside domain* for it",
        "  (never redrawn) and left out of its rates. A deterministic condition runs once per controller.",
        "- **Failed** = a violation of the realised state (abs(q - q_center) > b1 or abs(q') > b2), a breakdown, a",
        "  divergence or a rejected command; a command beyond tau_d is saturation (the motor clamps it): reported,",
        "  not a failure. Rates are k/N with the exact (Clopper-Pearson) 95 % interval.",
        "- **rms e1**: the mean over joints of a run's rms tracking error; the median over seeds with a bootstrap",
        "  95 % interval, and CVaR 0.5 (the mean of the worst half). Never pooled across arms: the `all` rows pool",
        "  failure counts and rms e1 over the reference's amplitude (normalised) only.",
        f"- **Paired tests** against `{ref}`: Wilcoxon signed-rank on rms e1 (median paired difference, this minus"
        if ref else "- **Paired tests**: none (the suite's reference controller is not in it).",
        f"  `{ref}`) and exact McNemar on failures (pairs where only this one / only `{ref}` failed), p Holm-adjusted"
        if ref else "",
        "  over the controllers of each arm and condition; **F** / **E** marks a failure / tracking difference",
        "  significant at 0.05." if ref else "",
        "- `ctc_oracle` uses the plant's exact model: an upper bound, not a competitor.",
        "",
    ]
    lines = [x for x in lines if x != "" or True]
    # ---------------------------------------------------------------- headline per arm
    lines += ["## Failures per arm", ""]
    for arm in cfg.arms:
        lines += [f"### `{arm}`", "", "| controller | " + " | ".join(f"`{c}`" for c in cfg.conditions) + " |",
                  "|---|" + "---|" * len(cfg.conditions)]
        for ctrl in cfg.controllers:
            cells_ = [get.get((cond, arm, ctrl), {}) for cond in cfg.conditions]
            lines.append(f"| `{ctrl}` | " + " | ".join(_rate_cell(c) + _significant(c) for c in cells_) + " |")
        lines.append("")
    lines += ["### All arms pooled (failure counts; median rms e1 over the reference amplitude)", "",
              "| controller | " + " | ".join(f"`{c}`" for c in cfg.conditions) + " |", "|---|" + "---|" * len(cfg.conditions)]
    for ctrl in cfg.controllers:
        cs = [get.get((cond, "all", ctrl), {}) for cond in cfg.conditions]
        lines.append(f"| `{ctrl}` | " + " | ".join(
            f"{_rate_cell(c)}; {_f(c.get('rms_e1_normalised_median'))}" if c else "-" for c in cs) + " |")
    lines.append("")
    # ---------------------------------------------------------------- per condition
    for cname, ccfg in cfg.conditions.items():
        cc = [c for c in cells if c.condition == cname]
        rnd = cc and cc[0].random
        lines += [f"## Condition `{cname}`", "",
                  (ccfg.description + " " if ccfg.description else "")
                  + f"Overrides: {', '.join(f'`{s}`' for s in ccfg.set) or 'none'}"
                  + (f"; bound to `{ccfg.bind}` at level {ccfg.level or DEFAULT_LEVEL[ccfg.bind]:g}" if ccfg.bind else "")
                  + (f"; {len(cc[0].seeds)} seeds (random)." if rnd else "; deterministic: one run per controller."), ""]
        lines += ["Constraint activity (peak abs(y_d - q_center)/b1, abs(y_d')/b2, computed torque/tau_d of the reference; "
                  "and of `ctc_oracle`'s runs, 1 - its smallest margin): "
                  + "; ".join(_activity(c, get.get((cname, c.arm, "ctc_oracle"))) for c in cc) + ".", ""]
        for arm in cfg.arms:
            lines += [f"### `{cname}` on `{arm}`", "",
                      "| controller | runs (outside domain) | failed k/N (95 % CI) | violated / breakdown / diverged / "
                      "rejected | rms e1 median (95 % CI) (rad) | CVaR 0.5 (rad) | "
                      + (f"vs `{ref}`: median diff. rms e1, p | failures only this / only `{ref}`, p | " if ref else "")
                      + "min margin q / q' / tau | saturated | us/step |",
                      "|---|---|---|---|---|---|" + ("---|---|" if ref else "") + "---|---|---|"]
            for ctrl in cfg.controllers:
                c = get.get((cname, arm, ctrl))
                if c is None:
                    continue
                kinds = " / ".join(str(c.get(s, 0)) for s in ("violated", "breakdown", "diverged", "rejected"))
                rms = (f"{_f(c['rms_e1_median'], '{:.4g}')} ({_f(c['rms_e1_low'], '{:.3g}')}-"
                       f"{_f(c['rms_e1_high'], '{:.3g}')})") if c["rms_e1_median"] is not None else "-"
                mm = " / ".join(_f(c[f"min_margin_{k}"]) for k in ("q", "qd", "tau"))
                row = (f"| `{ctrl}` | {c['valid']} ({c['outside_domain']}) | {_rate_cell(c)} | {kinds} | {rms} | "
                       f"{_f(c['rms_e1_cvar50'], '{:.4g}')} | ")
                if ref:
                    if ctrl == ref:
                        row += "(reference) | (reference) | "
                    else:
                        row += (f"{_f(c['delta_rms_e1'], '{:+.3g}')}, p {_f(c.get('p_rms_holm'), '{:.2g}')}"
                                f"{' **E**' if (c.get('p_rms_holm') or 1) < stats.ALPHA else ''} | "
                                f"{_f(c['only_this_failed'], '{}')} / {_f(c['only_reference_failed'], '{}')}, "
                                f"p {_f(c.get('p_failures_holm'), '{:.2g}')}"
                                f"{' **F**' if (c.get('p_failures_holm') or 1) < stats.ALPHA else ''} | ")
                row += f"{mm} | {_f(c['saturated_fraction'], '{:.3f}')} | {_f(c['time_per_step_us'], '{:.1f}')} |"
                lines.append(row)
            lines.append("")
    # ---------------------------------------------------------------- significance
    if ref:
        sig = [c for c in table if c["arm"] != "all" and c["controller"] != ref and _significant(c)]
        lines += ["## Significant differences", "",
                  f"Against `{ref}`, Holm-adjusted p < {stats.ALPHA:g} (F: failures, McNemar; E: rms e1, Wilcoxon):", ""]
        if not sig:
            lines.append("none.")
        for c in sig:
            parts = []
            if (c.get("p_failures_holm") or 1) < stats.ALPHA:
                parts.append(f"fails {'more' if c['only_this_failed'] > c['only_reference_failed'] else 'less'} often "
                             f"({c['only_this_failed']} vs {c['only_reference_failed']} discordant pairs, p {c['p_failures_holm']:.2g})")
            if (c.get("p_rms_holm") or 1) < stats.ALPHA:
                parts.append(f"tracks {'worse' if c['delta_rms_e1'] > 0 else 'better'} (median difference "
                             f"{c['delta_rms_e1']:+.3g} rad, p {c['p_rms_holm']:.2g})")
            lines.append(f"- `{c['controller']}` on `{c['arm']}`, `{c['condition']}`: " + "; ".join(parts) + ".")
        lines.append("")
    lines += ["## Figures", "", f"![failure rates with 95 % intervals]({figdir}/failure_rates.png)", "",
              f"![smallest margins]({figdir}/margins.png)", "", SUITE_FORMAT]
    return "\n".join(lines) + "\n"


#: The suite format (the shipped suites' README.md), printed at the end of every generated page.
SUITE_FORMAT = (SUITES_DIR / "README.md").read_text(encoding="utf-8") if (SUITES_DIR / "README.md").is_file() else ""


def _activity(cell: Cell, oracle: dict | None) -> str:
    a = cell.activity
    text = f"`{cell.arm}` reference q {a['q']:.2f}, q' {a['qd']:.2f}, tau {a['tau']:.2f}"
    if oracle and oracle.get("valid"):
        vals = [None if oracle.get(f"min_margin_{k}") is None else 1 - oracle[f"min_margin_{k}"] for k in ("q", "qd", "tau")]
        text += " / oracle " + ", ".join(f"{k} {_f(x, '{:.2f}')}" for k, x in zip(("q", "q'", "tau"), vals))
    return text


def _figures(folder: Path, rows: list[dict], cfg: BenchmarkCfg, table: list[dict]) -> list[Path]:
    """failure_rates.png (k/N with 95 % intervals, per arm, condition and controller) and
    margins.png (the distribution over seeds of each run's smallest margin of the box, q and q')."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from blf_mujoco.plots import save

    folder.mkdir(parents=True, exist_ok=True)
    get = {(c["condition"], c["arm"], c["controller"]): c for c in table}
    conds, ctrls = list(cfg.conditions), cfg.controllers
    width = 0.8 / max(len(ctrls), 1)
    fig, axes = plt.subplots(len(cfg.arms), 1, figsize=(max(8, 1.2 * len(conds) * max(1, len(ctrls) / 4)),
                                                        2.6 * len(cfg.arms)), squeeze=False)
    for a, arm in enumerate(cfg.arms):
        ax = axes[a, 0]
        for j, ctrl in enumerate(ctrls):
            xs, ys, lo, hi = [], [], [], []
            for i, cond in enumerate(conds):
                c = get.get((cond, arm, ctrl))
                if c and c.get("failure_rate") is not None:
                    xs.append(i + (j - len(ctrls) / 2 + 0.5) * width)
                    ys.append(c["failure_rate"])
                    lo.append(c["failure_rate"] - c["failure_low"])
                    hi.append(c["failure_high"] - c["failure_rate"])
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", ms=3, capsize=2, label=ctrl)
        ax.set_xticks(range(len(conds)), conds, fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("failure rate")
        ax.set_title(arm, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=6, ncol=min(5, len(ctrls)), loc="upper left")
    fig.tight_layout()
    paths = [save(fig, folder / "failure_rates.png", dpi=100)]
    fig, axes = plt.subplots(len(cfg.arms), len(conds), figsize=(2.4 * len(conds), 2.4 * len(cfg.arms)), squeeze=False,
                             sharey=True)
    for a, arm in enumerate(cfg.arms):
        for i, cond in enumerate(conds):
            ax = axes[a, i]
            data = []
            for ctrl in ctrls:
                vals = [min(x, y) for r in rows if r["arm"] == arm and r["condition"] == cond and r["controller"] == ctrl
                        and (x := _num(r.get("min_margin_q"))) is not None and (y := _num(r.get("min_margin_qd"))) is not None]
                data.append(vals or [np.nan])
            ax.boxplot(data, widths=0.6, showfliers=True, flierprops={"markersize": 2})
            ax.axhline(0, color="k", lw=0.8)
            ax.set_xticks(range(1, len(ctrls) + 1), ctrls, rotation=90, fontsize=6)
            ax.set_title(f"{arm}: {cond}", fontsize=7)
            ax.grid(alpha=0.3)
        axes[a, 0].set_ylabel("smallest margin of q, q'")
    fig.tight_layout()
    paths.append(save(fig, folder / "margins.png", dpi=90))
    return paths


# ----------------------------------------------------------------------------------------- CLI
def add_parser(sub, parents) -> None:
    """The ``benchmark`` subcommand (blf_mujoco/cli.py)."""
    b = sub.add_parser("benchmark", parents=parents,
                       help="run a benchmark suite: arms x conditions x controllers x seeds, with intervals and paired tests")
    b.add_argument("suite", nargs="?", default="default",
                   help=f"suite TOML file, or a shipped one by name ({', '.join(shipped_suites())}); default: default")
    b.add_argument("--out", help="output folder (default runs/benchmarks/<benchmark.name>)")
    b.add_argument("--docs", help="also write the Markdown page here (e.g. docs/benchmark.md), its figures beside it")
    b.add_argument("--executor", choices=("local", "dask"), default="local")
    b.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    b.add_argument("--address", help="Dask scheduler address, e.g. tcp://10.0.0.1:8786")
    b.add_argument("--quiet", action="store_true", help="no progress bar, no tables")
    b.add_argument("--yes", action="store_true", help=f"run more than {batch.MAX_POINTS:,} runs, or more workers than cores")
    b.set_defaults(func=cmd_benchmark)


def cmd_benchmark(args) -> int:
    command = "blf-mujoco " + " ".join(sys.argv[1:]) if sys.argv and sys.argv[0].endswith(
        ("blf-mujoco", "__main__.py")) else f"blf-mujoco benchmark {args.suite}"
    from blf_mujoco.cli import refuse_empty_paths

    refuse_empty_paths(args, str(args.suite), "--out", "--docs")
    out = Path(args.out) if args.out is not None else None
    s = run_benchmark(args.suite, out, executor=args.executor, workers=args.workers, address=args.address,
                      progress=not args.quiet, command=command, docs=Path(args.docs) if args.docs is not None else None,
                      yes=args.yes)
    if not args.quiet:
        print(f"{s['runs']} runs ({s['ran']} run, {s['resumed']} resumed) in {s['wall_s']:.1f} s "
              f"({s['wall_s'] / 60:.1f} min)")
        print(f"output: {out or Path('runs') / 'benchmarks' / s['name']}")
        if args.docs:
            print(f"wrote {args.docs}")
    return 0
