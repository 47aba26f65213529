"""Planning and running a suite: its cells (condition x arm, with the seeds and the binding
adjustments), each run composed (one horizon, the suite's overrides, the seed, the controller)
and run through :mod:`blf_mujoco.batch`; the ``benchmark`` subcommand."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from blf_mujoco import batch, outputs, presets, sweep
from blf_mujoco.benchmark.ablation import ablation_table
from blf_mujoco.benchmark.page import markdown
from blf_mujoco.benchmark.plots import _figures
from blf_mujoco.benchmark.suite import DEFAULT_LEVEL, BenchmarkCfg, Cell, load, shipped_suites
from blf_mujoco.benchmark.tables import _write_cells, cell_table
from blf_mujoco.errors import ConfigValueError, ScenarioError


# ------------------------------------------------------------------------------------ planning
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
                bad = batch.scenario_key_error(exc, keys)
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
    for name, table in cfg.arm_compare.get(cell.arm, {}).items():  # over the suite's, key by key
        tables[name] = presets.merge(tables.get(name, {}), table)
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
    if docs is not None:  # the page and its figures' folder, both checked before anything runs
        outputs.check_output_file(Path(docs), "--docs", source, "benchmark", inputs=[spath, *arms.values()])
        outputs.check_output_path(figures_folder(Path(docs)), "--docs", source, folder=True, replaces=True)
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

        bar = batch.progress_bar(progress, cfg.name, n_runs)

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
    abl = ablation_table(rows, cfg)
    if abl:
        _write_cells(abl, out / "ablation.csv")
    wall = time.perf_counter() - t0
    summary = {"name": cfg.name, "suite": str(spath), "runs": len(rows), "resumed": c.resumed, "ran": c.ran,
               "stale": c.stale, "stale_reasons": dict(c.stale_reasons), "wall_s": wall,
               "workers": ex.workers if executor == "local" else None, "cells": table,
               **({"ablation": abl} if abl else {}),
               "conditions": [{"condition": x.condition, "arm": x.arm, "random": x.random, "seeds": len(x.seeds),
                               "activity": x.activity} for x in cells]}
    outputs.write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    cmd = command or f"blf-mujoco benchmark {path}"
    figs = _figures(out / "figures", rows, cfg, table)
    outputs.write_atomic(out / "benchmark.md", markdown(cfg, spath, summary, cmd, cells, "figures"))
    if docs is not None:
        docs = Path(docs)
        docs.parent.mkdir(parents=True, exist_ok=True)
        fig_dir = figures_folder(docs)
        folder = outputs.RunFolder(fig_dir, source, what="--docs", kind="figures")
        with folder.writing() as staging:
            for f in figs:
                outputs.write_atomic(staging / f.name, f.read_bytes())
        outputs.write_atomic(docs, markdown(cfg, spath, summary, cmd, cells, fig_dir.name))
    return summary



def figures_folder(docs: Path) -> Path:
    """Where ``--docs PAGE`` puts the page's figures: ``PAGE_figures/`` beside it (a folder this tool
    writes whole, with its manifest)."""
    return docs.parent / f"{docs.stem}_figures"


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

    outputs.refuse_empty_paths(args, str(args.suite), "--out", "--docs")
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
