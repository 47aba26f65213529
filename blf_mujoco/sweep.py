"""Sweeps: one base scenario, a grid or random sampling over any of its keys, many runs.

    blf-mujoco sweep SWEEP.toml [--out DIR] [--workers N] [--executor local|dask --address tcp://...]

A sweep file has one table, ``[sweep]`` (every key documented in docs/sweeps.md):

    [sweep]
    name = "k1_grid"
    base = "../paper_one_link.toml"        # relative to the sweep file
    mode = "grid"                           # or "random"
    set = ["sim.t_end=10"]                  # overrides applied to every run
    [sweep.grid]
    "controller.k1" = [0.3, 0.4, 0.5]
    [sweep.random]                          # mode = "random": samples draws of every key
    "scenario.seed" = {integers = [0, 1000000]}
    "controller.lambda2" = {uniform = [2.0, 8.0]}

Each run is the base scenario with its point's values set through the same validation as
``--set``; its folder under ``DIR/runs/`` is named by a hash of its resolved scenario, and holds
``params.json``, ``scenario.toml`` and, once finished, ``metrics.json`` (written last, atomically).
A restarted sweep skips the runs whose ``metrics.json`` exists and loses none of their results.
A point whose scenario is invalid for its values (say an initial error outside a barrier) is
recorded with status ``invalid`` and its error, not counted as a controller failure.

Execution goes through the standard ``concurrent.futures.Executor`` interface: a local process
pool by default, or a Dask cluster's executor (``distributed.Client(address).get_executor()``);
the simulation has one code path, :func:`run_point`, whatever executes it.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.schema import StrictModel, validate_table


class RandomSpec(StrictModel):
    """One of: uniform = [low, high] (float), integers = [low, high) (int), choice = [values...]."""

    uniform: list[float] | None = Field(default=None, min_length=2, max_length=2)
    integers: list[int] | None = Field(default=None, min_length=2, max_length=2)
    choice: list[Any] | None = Field(default=None, min_length=1)

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("uniform", "integers", "choice") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of uniform, integers, choice (got {given or 'none'})")
        if self.uniform is not None and not self.uniform[0] <= self.uniform[1]:
            raise ValueError("uniform needs low <= high")
        if self.integers is not None and not self.integers[0] < self.integers[1]:
            raise ValueError("integers needs low < high")
        return self


class SweepCfg(StrictModel):
    name: str
    base: str  # base scenario, relative to the sweep file
    description: str = ""
    mode: Literal["grid", "random"] = "grid"
    samples: int = Field(default=100, ge=1)  # random mode: number of points
    seed: int = Field(default=0, ge=0)  # random mode: the sweep's own generator
    set: list[str] = Field(default_factory=list)  # overrides applied to every run
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    random: dict[str, RandomSpec] = Field(default_factory=dict)
    keep_timeseries: bool = False  # also write each run's timeseries.npz
    plots: bool = True  # metric-versus-key plots of the sweep


class SweepFile(StrictModel):
    sweep: SweepCfg


def _toml_literal(v: Any) -> str:
    from blf_mujoco.scenario import _toml_value

    return _toml_value(v.item() if isinstance(v, np.generic) else v)


def load(path: str | Path) -> tuple[SweepCfg, Path]:
    """Read and validate a sweep file; returns the config and the base scenario's path."""
    path = Path(path)
    source = str(path)
    try:
        table = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"invalid TOML: {exc}") from None
    try:
        cfg = validate_table(SweepFile, table, "").sweep
    except ConfigValueError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None
    base = (path.parent / cfg.base).resolve()
    if not base.is_file():
        raise ScenarioError(source, "sweep.base", f"no such scenario file: {base}")
    if cfg.mode == "grid" and not cfg.grid:
        raise ScenarioError(source, "sweep.grid", "mode 'grid' needs at least one key with values")
    if cfg.mode == "random" and not cfg.random:
        raise ScenarioError(source, "sweep.random", "mode 'random' needs at least one key")
    for key, values in cfg.grid.items():
        if not values:
            raise ScenarioError(source, f"sweep.grid.{key}", "needs at least one value")
    return cfg, base


def points(cfg: SweepCfg) -> list[dict[str, Any]]:
    """The sweep's points: key -> value, in a fixed order (grid: product; random: seeded draws)."""
    if cfg.mode == "grid":
        keys = list(cfg.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(cfg.grid[k] for k in keys))]
    rng = np.random.default_rng(cfg.seed)
    out = []
    for _ in range(cfg.samples):
        p = {}
        for key, spec in cfg.random.items():
            if spec.uniform is not None:
                p[key] = float(rng.uniform(*spec.uniform))
            elif spec.integers is not None:
                p[key] = int(rng.integers(*spec.integers))
            else:
                p[key] = spec.choice[int(rng.integers(len(spec.choice)))]
        out.append(p)
    return out


def overrides_for(cfg: SweepCfg, point: dict[str, Any]) -> list[str]:
    return list(cfg.set) + [f"{k}={_toml_literal(v)}" for k, v in point.items()]


def run_hash(resolved_toml: str) -> str:
    return hashlib.sha256(resolved_toml.encode()).hexdigest()[:16]


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------- one run
def run_point(base: str, overrides: list[str], run_dir: str, point: dict[str, Any],
              keep_timeseries: bool = False) -> dict:
    """Run one point (in whatever process executes it) and return its table row.

    Writes ``params.json`` and ``scenario.toml`` first and ``metrics.json`` last (atomically), so
    that a folder with ``metrics.json`` is a finished run. An invalid point writes ``error.json``.
    """
    from blf_mujoco import metrics as metrics_mod
    from blf_mujoco import runner, scenario

    from blf_mujoco import __version__

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    _atomic_write(run_dir / "params.json", json.dumps({"point": point, "overrides": overrides,
                                                       "blf_mujoco": __version__}, indent=2) + "\n")
    try:
        res = scenario.resolve(scenario.load(base, overrides))
        (run_dir / "scenario.toml").write_text(scenario.to_toml(res.to_dict()))
        setup = runner.build(res)
    except ScenarioError as exc:
        error = {"status": "invalid", "error": f"{exc.key}: {exc.message}"}
        _atomic_write(run_dir / "error.json", json.dumps(error, indent=2) + "\n")
        return row(point, run_dir.name, None, error["error"])
    result = runner.simulate(setup)
    if keep_timeseries:
        import numpy as _np

        _np.savez_compressed(run_dir / "timeseries.npz", **result.series)
    m = metrics_mod.jsonable(result.metrics)
    _atomic_write(run_dir / "metrics.json", json.dumps(m, indent=2) + "\n")
    return row(point, run_dir.name, m, None)


CONSTRAINTS = ("q", "qd", "tau", "e1", "e2", "e3")


def _mean(v):
    vals = [x for x in (v or []) if x is not None]
    return float(np.mean(vals)) if vals else None


def row(point: dict, run: str, m: dict | None, error: str | None) -> dict:
    """One table row: the point's values, then the headline metrics (joint means or worst joint)."""
    r: dict[str, Any] = {"run": run, **point}
    if m is None:
        r.update(status="invalid", error=error)
        return r
    r.update(status=m["status"], stop_reason=m.get("stop_reason"), t_end=m["t_end"],
             rms_e1=_mean(m["rms_e1"]), rms_e1_settled=_mean(m["rms_e1_settled"]),
             max_abs_e1=max(x for x in m["max_abs_e1"] if x is not None) if m["max_abs_e1"] else None,
             saturated_fraction=max(m["saturated_fraction"] or [0.0]),
             rms_f_tilde_settled=_mean(m.get("rms_f_tilde_settled")), wall_time_s=m["wall_time_s"])
    for c in CONSTRAINTS:
        if c in m["violations"]:
            r[f"violations_{c}"] = int(sum(m["violations"][c]))
            mm = [x for x in (m["min_margin"][c] or []) if x is not None]
            r[f"min_margin_{c}"] = min(mm) if mm else None
    return r


# ---------------------------------------------------------------------------------- the sweep
def summarise(rows: list[dict]) -> dict:
    """Failure rate, mean and worst-case tracking (CVaR at 0.5, as safe-control-gym reports), margins."""
    rows = sorted(rows, key=lambda r: r["run"])  # order-independent sums (runs finish in any order)
    valid = [r for r in rows if r["status"] != "invalid"]
    failed = [r for r in valid if r["status"] != "ok"]
    rms = np.array([r["rms_e1"] for r in valid if r.get("rms_e1") is not None])
    out: dict[str, Any] = {
        "runs": len(rows),
        "invalid": len(rows) - len(valid),
        "valid": len(valid),
        "failed": len(failed),
        "failure_rate": len(failed) / len(valid) if valid else None,
        "breached": sum(r["status"] == "breached" for r in valid),
        "diverged": sum(r["status"] == "diverged" for r in valid),
    }
    if rms.size:
        worst = np.sort(rms)[::-1][: max(1, int(math.ceil(0.5 * rms.size)))]
        out.update(rms_e1_mean=float(rms.mean()), rms_e1_cvar50=float(worst.mean()),
                   rms_e1_worst=float(rms.max()))
    margins = {}
    for c in CONSTRAINTS:
        vals = [r[f"min_margin_{c}"] for r in valid if r.get(f"min_margin_{c}") is not None]
        if vals:
            margins[c] = float(min(vals))
    out["min_margin"] = margins
    return out


def _write_table(rows: list[dict], path: Path) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in sorted(rows, key=lambda r: r["run"]):
            w.writerow(r)


def _plot(rows: list[dict], keys: list[str], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    valid = [r for r in rows if r["status"] != "invalid"]
    for key in keys:
        xs = [r[key] for r in valid]
        if not xs or not all(isinstance(x, (int, float)) for x in xs):
            continue
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
        colors = ["tab:blue" if r["status"] == "ok" else "tab:red" for r in valid]
        axes[0].scatter(xs, [r["rms_e1"] for r in valid], c=colors, s=10)
        axes[0].set_ylabel("rms e1 (rad), mean over joints")
        margin = [min(v for c in ("q", "qd", "tau") if (v := r.get(f"min_margin_{c}")) is not None)
                  for r in valid]
        axes[1].scatter(xs, margin, c=colors, s=10)
        axes[1].axhline(0, color="k", lw=0.8)
        axes[1].set_ylabel("min margin over q, q', tau")
        for ax in axes:
            ax.set_xlabel(key)
            ax.grid(alpha=0.3)
        fig.suptitle(f"{out.name}: blue ok, red breached/diverged", fontsize=9)
        fig.tight_layout()
        p = out / f"sweep_{key.replace('.', '_')}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        written.append(p)
    return written


def make_executor(kind: str, workers: int | None, address: str | None) -> tuple[Executor, Callable[[], None]]:
    """A concurrent.futures executor and its shutdown: a local process pool, or a Dask cluster's."""
    if kind == "local":
        import multiprocessing

        ex = ProcessPoolExecutor(max_workers=workers or os.cpu_count(),
                                 mp_context=multiprocessing.get_context("spawn"))
        return ex, lambda: ex.shutdown(wait=True, cancel_futures=True)
    try:
        from distributed import Client
    except ImportError:
        raise ScenarioError("--executor", "dask", "needs the 'distributed' package "
                            "(pip install -e \".[cluster]\")") from None
    if not address:
        raise ScenarioError("--executor", "dask", "needs --address tcp://scheduler:port")
    client = Client(address)
    return client.get_executor(), client.close


def run_sweep(path: str | Path, out: Path | None = None, executor: str = "local", workers: int | None = None,
              address: str | None = None, progress: bool = True) -> dict:
    """Run (or resume) a sweep; returns its summary. Writes DIR/results.csv, summary.json, summary.md."""
    from blf_mujoco import scenario

    cfg, base = load(path)
    out = Path(out) if out else Path("runs") / "sweeps" / cfg.name
    pts = points(cfg)
    # Check the keys once in this process (a typo fails the whole sweep, before any run).
    first = scenario.load(base, overrides_for(cfg, pts[0]))
    del first
    todo, rows, seen = [], [], set()
    for p in pts:
        ov = overrides_for(cfg, p)
        try:
            res = scenario.resolve(scenario.load(base, ov))
            h = run_hash(scenario.to_toml(res.to_dict()))
        except ScenarioError as exc:
            h = run_hash("\n".join(ov))
            if h not in seen:
                seen.add(h)
                rows.append(row(p, h, None, f"{exc.key}: {exc.message}"))
            continue
        if h in seen:  # the same resolved scenario twice (a repeated grid value): one run, one row
            continue
        seen.add(h)
        run_dir = out / "runs" / h
        done, failed = run_dir / "metrics.json", run_dir / "error.json"
        if done.is_file():
            rows.append(row(p, h, json.loads(done.read_text()), None))
        elif failed.is_file():  # invalid at build time last time: the same again, no rerun
            rows.append(row(p, h, None, json.loads(failed.read_text())["error"]))
        else:
            todo.append((p, ov, run_dir))
    out.mkdir(parents=True, exist_ok=True)
    skipped = len(rows)
    if todo:
        ex, shutdown = make_executor(executor, workers, address)
        try:
            futures = [ex.submit(run_point, str(base), ov, str(d), p, cfg.keep_timeseries)
                       for p, ov, d in todo]
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(pts), initial=skipped, desc=cfg.name, unit="run", smoothing=0.1)
            failures = sum(r["status"] not in ("ok", "invalid") for r in rows)
            for fut in as_completed(futures):
                r = fut.result()
                rows.append(r)
                failures += r["status"] not in ("ok", "invalid")
                if bar is not None:
                    bar.set_postfix(failed=failures, invalid=sum(x["status"] == "invalid" for x in rows))
                    bar.update(1)
            if bar is not None:
                bar.close()
        finally:
            shutdown()
    _write_table(rows, out / "results.csv")
    summary = summarise(rows)
    summary.update(name=cfg.name, base=str(base), points=len(pts), distinct=len(rows), resumed=skipped)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary))
    if cfg.plots:
        _plot(rows, list(pts[0]), out)
    return summary


def summary_markdown(s: dict) -> str:
    fr = "-" if s["failure_rate"] is None else f"{s['failure_rate']:.1%}"
    lines = [f"# Sweep `{s['name']}`", "", f"base: `{s['base']}`", "",
             "| runs | invalid | valid | failed (breached / diverged) | failure rate |",
             "|---|---|---|---|---|",
             f"| {s['runs']} | {s['invalid']} | {s['valid']} | {s['failed']} ({s['breached']} / "
             f"{s['diverged']}) | {fr} |", ""]
    if "rms_e1_mean" in s:
        lines += ["| rms e1 mean (rad) | CVaR 0.5 (rad) | worst (rad) |", "|---|---|---|",
                  f"| {s['rms_e1_mean']:.4g} | {s['rms_e1_cvar50']:.4g} | {s['rms_e1_worst']:.4g} |", ""]
    if s["min_margin"]:
        lines += ["| " + " | ".join(f"min margin {c}" for c in s["min_margin"]) + " |",
                  "|" + "---|" * len(s["min_margin"]),
                  "| " + " | ".join(f"{v:.3f}" for v in s["min_margin"].values()) + " |", ""]
    return "\n".join(lines)
