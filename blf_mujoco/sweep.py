"""Sweeps: one base scenario, a grid or random sampling over any of its keys, many runs.

    blf-mujoco sweep SWEEP.toml [--out DIR] [--workers N] [--executor local|dask --address tcp://...] [--yes]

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
``--set``. The points are generated and validated one at a time as they are submitted, and run
through the batch machinery of :mod:`blf_mujoco.batch` (its folder, lock, resume by fingerprint,
executors, one atomic writer): ``DIR/runs/<hash>/`` per run, ``results.csv`` in the points' order,
``summary.json``, ``summary.md`` and plots.

A point whose scenario is invalid for its values (say an initial state outside the box) is a row
with status ``invalid`` and its error, not a controller failure. Before anything is written, a
probe of the points (the first one, and for a grid each value of each key once) is checked: a key
unknown to the scenario (a typo), or a base scenario (with ``sweep.set``) that is invalid and that
no probed point makes valid, is an error of the sweep (one line, nothing written).

A point whose run did not finish (its worker process died, or it raised) is a row with status
``failed`` and the reason, also in its folder's ``error.json``; the local pool is recreated and the
sweep goes on. A restarted sweep reruns failed points and any point whose fingerprint changed.
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from blf_mujoco import batch, outputs, stats
from blf_mujoco.batch import NO_METRICS, TEST_KILL_ENV  # noqa: F401  (re-exported: tests, docs)
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.schema import SafeName, StrictModel, validate_table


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
    name: SafeName  # the folder runs/sweeps/<name>: a safe file name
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
    """Read and validate a sweep file (or a shipped one by name, ``sweeps/NAME``); returns the
    config and the base scenario's path."""
    from blf_mujoco.scenario import locate, read_toml

    path = locate(path)
    source = str(path)
    table = read_toml(path, source)  # one line for unreadable, non-UTF-8 or malformed files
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


def count(cfg: SweepCfg) -> int:
    """The number of points (before repeated ones are merged)."""
    return math.prod(len(v) for v in cfg.grid.values()) if cfg.mode == "grid" else cfg.samples


def iter_points(cfg: SweepCfg) -> Iterator[dict[str, Any]]:
    """The sweep's points, key -> value, generated one at a time in a fixed order (grid: the
    product, the last key fastest; random: seeded draws, one generator for the sweep)."""
    if cfg.mode == "grid":
        keys = list(cfg.grid)
        for combo in itertools.product(*(cfg.grid[k] for k in keys)):
            yield dict(zip(keys, combo))
        return
    rng = np.random.default_rng(cfg.seed)
    for _ in range(cfg.samples):
        p = {}
        for key, spec in cfg.random.items():
            if spec.uniform is not None:
                p[key] = float(rng.uniform(*spec.uniform))
            elif spec.integers is not None:
                p[key] = int(rng.integers(*spec.integers))
            else:
                p[key] = spec.choice[int(rng.integers(len(spec.choice)))]
        yield p


def points(cfg: SweepCfg) -> list[dict[str, Any]]:
    """Every point as a list (small sweeps, tests); a sweep itself uses :func:`iter_points`."""
    return list(iter_points(cfg))


def _probe(cfg: SweepCfg) -> list[dict[str, Any]]:
    """The points checked before anything is written: the first, and for a grid each value of each
    key once (the others at their first value); for random sampling the first 32."""
    if cfg.mode == "random":
        return list(itertools.islice(iter_points(cfg), 32))
    first = {k: v[0] for k, v in cfg.grid.items()}
    out = [first]
    for k, values in cfg.grid.items():
        out += [{**first, k: v} for v in values[1:]]
    return out


def overrides_for(cfg: SweepCfg, point: dict[str, Any]) -> list[str]:
    """The point's overrides: one horizon for every point (a breakdown goes on under the controller's
    fallback: :data:`blf_mujoco.scenario.ONE_HORIZON`), then ``sweep.set``, then its values."""
    from blf_mujoco.scenario import ONE_HORIZON

    return [ONE_HORIZON, *cfg.set] + [f"{k}={_toml_literal(v)}" for k, v in point.items()]


#: The margins of a row: the box (q, q') and the commanded torque, then the controller's barriers.
CONSTRAINTS = ("q", "qd", "tau", "e1", "e2", "e3")


def _mean(v):
    vals = [x for x in (v or []) if x is not None]
    return float(np.mean(vals)) if vals else None


def _worst(v):
    vals = [x for x in (v or []) if x is not None]
    return min(vals) if vals else None


def row(point: dict, run: str, result: dict) -> dict:
    """One table row: the point's values, then the headline metrics (joint means or worst joint),
    each failure kind apart (docs/outputs.md). Without metrics, the status
    (:data:`blf_mujoco.batch.NO_METRICS`) and the one-line ``error``."""
    r: dict[str, Any] = {"run": run, **point}
    m = result.get("metrics")
    if m is None:
        r.update(status=result["status"], error=result.get("error"))
        return r
    v, margins = m["violations"], m["min_margin"]
    r.update(status=m["status"], error=None, failed=m["failed"], stop_reason=m.get("stop_reason"),
             t_end=m["t_end"], rms_e1=_mean(m["rms_e1"]), rms_e1_settled=_mean(m["rms_e1_settled"]),
             rms_e1_normalised=m.get("rms_e1_normalised"),
             max_abs_e1=max(x for x in m["max_abs_e1"] if x is not None) if m["max_abs_e1"] else None,
             violations_q=int(sum(v.get("q", []))), violations_qd=int(sum(v.get("qd", []))),
             violation_max_excess_q=max(m["violation_max_excess"].get("q") or [0.0]),
             violation_max_excess_qd=max(m["violation_max_excess"].get("qd") or [0.0]),
             tau_demand_steps=int(sum(m["saturation_steps"])),
             saturated_fraction=max(m["saturated_fraction"] or [0.0]),
             breakdown_time=m.get("breakdown_time"),
             rms_f_tilde_settled=_mean(m.get("rms_f_tilde_settled")), wall_time_s=m["wall_time_s"],
             steps=m.get("steps"))
    for c in ("q", "qd", "tau"):
        r[f"min_margin_{c}"] = _worst(margins.get(c))
    for c in ("e1", "e2", "e3"):
        if c in (m.get("barrier_violations") or {}):
            r[f"barrier_violations_{c}"] = int(sum(m["barrier_violations"][c]))
            r[f"min_margin_{c}"] = _worst(m["barrier_min_margin"][c])
    return r


# ---------------------------------------------------------------------------------- the summary
def _num(v):
    try:
        return float(v) if v is not None else None
    except ValueError:
        return None


class Summary:
    """Failure rate, mean and worst-case tracking (CVaR at 0.5, as safe-control-gym reports),
    margins: accumulated row by row (one float per valid point is kept, for the CVaR)."""

    def __init__(self):
        self.runs = self.invalid = self.outside = self.errors = self.valid = self.failed = 0
        self.kinds = {k: 0 for k in ("violated", "breakdown", "diverged", "rejected", "error")}
        self.rms: list[float] = []
        self.margins: dict[str, float] = {}

    def add(self, r: dict) -> None:
        self.runs += 1
        status = r["status"]
        if status == "invalid":
            self.invalid += 1
        elif status == "outside_domain":
            self.outside += 1
        elif status == "failed":
            self.errors += 1
        if status in NO_METRICS:
            return
        self.valid += 1
        if status != "ok":
            self.failed += 1
        if status in self.kinds:
            self.kinds[status] += 1
        if (v := _num(r.get("rms_e1"))) is not None:
            self.rms.append(v)
        for c in CONSTRAINTS:
            v = _num(r.get(f"min_margin_{c}"))
            if v is not None:
                self.margins[c] = min(self.margins.get(c, math.inf), v)

    def result(self) -> dict:
        out: dict[str, Any] = {
            "runs": self.runs, "invalid": self.invalid, "outside_domain": self.outside,
            "errors": self.errors,  # runs that did not finish
            "valid": self.valid, "failed": self.failed,
            **dict(zip(("failure_rate", "failure_low", "failure_high"), stats.rate(self.failed, self.valid))),
            **self.kinds,  # the failed runs by status (what happened first: docs/outputs.md)
        }
        if self.rms:
            rms = np.sort(np.array(self.rms))[::-1]
            worst = rms[: max(1, int(math.ceil(0.5 * rms.size)))]
            out.update(rms_e1_mean=float(rms.mean()), rms_e1_cvar50=float(worst.mean()),
                       rms_e1_worst=float(rms.max()))
        out["min_margin"] = {c: self.margins[c] for c in CONSTRAINTS if c in self.margins}
        return out


def summarise(rows: list[dict]) -> dict:
    s = Summary()
    for r in rows:
        s.add(r)
    return s.result()


def _plot(rows_path: Path, keys: list[str], out: Path) -> list[Path]:
    """rms e1 and the smallest margin against each swept key (read back from results.csv)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from blf_mujoco.plots import save

    cols: dict[str, list] = {k: [] for k in keys}
    status, rms, margin = [], [], []
    for r in batch.read_rows(rows_path):
        if r["status"] in NO_METRICS:
            continue
        for k in keys:
            cols[k].append(_num(r.get(k)))
        status.append(r["status"])
        rms.append(_num(r.get("rms_e1")))
        m = [v for c in ("q", "qd", "tau") if (v := _num(r.get(f"min_margin_{c}"))) is not None]
        margin.append(min(m) if m else None)
    written = []
    colors = ["tab:blue" if s == "ok" else "tab:red" for s in status]
    for key in keys:
        xs = cols[key]
        if not xs or any(x is None for x in xs):
            continue
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
        axes[0].scatter(xs, [np.nan if v is None else v for v in rms], c=colors, s=10)
        axes[0].set_ylabel("rms e1 (rad), mean over joints")
        axes[1].scatter(xs, [np.nan if v is None else v for v in margin], c=colors, s=10)
        axes[1].axhline(0, color="k", lw=0.8)
        axes[1].set_ylabel("min margin over q, q', tau")
        for ax in axes:
            ax.set_xlabel(key)
            ax.grid(alpha=0.3)
        fig.suptitle(f"{out.name}: blue ok, red failed", fontsize=9)
        fig.tight_layout()
        written.append(save(fig, out / f"sweep_{key.replace('.', '_')}.png", dpi=100))
    return written


# ---------------------------------------------------------------------------------- running
def _check_probe(cfg: SweepCfg, base: Path, source: str):
    """Errors of the sweep itself, found on the probe points (:func:`_probe`) before anything is
    written: a key that is not a key of the scenario, or a base that no probed point makes valid.
    Returns the first valid probed point, resolved (None if none is)."""
    from blf_mujoco import scenario

    where = f"sweep.{cfg.mode}"
    keys = [(f"{where}.{k}", k) for k in (cfg.grid if cfg.mode == "grid" else cfg.random)]
    for i, text in enumerate(cfg.set):
        keys.append((f"sweep.set[{i}]", text.split("=", 1)[0].strip()))
    valid = None
    for p in _probe(cfg):
        try:
            res = scenario.resolve(scenario.load(base, overrides_for(cfg, p)))
        except ScenarioError as exc:
            bad = batch.scenario_key_error(exc, [k for _, k in keys])
            if bad is not None:
                raise ScenarioError(source, next(w for w, k in keys if k == bad),
                                    f"not a key of the scenario ({exc.key}: {exc.message})") from None
            continue
        valid = valid or res
    if valid is None:  # no probed point is valid: if the base is invalid on its own, that is the error
        for i, text in enumerate(cfg.set):
            try:
                scenario.parse_override(text)
            except ValueError as exc:
                raise ScenarioError(source, f"sweep.set[{i}]", str(exc)) from None
        scenario.resolve(scenario.load(base, list(cfg.set)))  # raises ScenarioError if so
    return valid


def run_sweep(path: str | Path, out: Path | None = None, executor: str = "local", workers: int | None = None,
              address: str | None = None, progress: bool = True, yes: bool = False) -> dict:
    """Run (or resume) a sweep; returns its summary. Writes DIR/results.csv, summary.json, summary.md.

    Everything that can make the sweep itself fail (the sweep file, its keys, the base scenario,
    its size, ``workers``, the Dask scheduler, the folder, its lock) is checked before any run
    starts; the output folder is claimed only once all but the lock have passed."""
    from blf_mujoco import runner, scenario

    cfg, base = load(path)
    source = str(path)
    n_points = count(cfg)
    batch.check_size(n_points, yes, "points", source, "sweep.samples" if cfg.mode == "random" else "sweep.grid")
    batch.check_workers(workers, yes)
    probed = _check_probe(cfg, base, source)
    out = Path(out) if out is not None else Path("runs") / "sweeps" / cfg.name
    ex = batch.Executor(executor, workers, address, allow_more=yes)
    fh = None
    try:
        outputs.claim_folder(out, "sweep", cfg.name, source)
        fh = batch.lock(out)
        batch.cleanup(out)
        keys = list(cfg.grid if cfg.mode == "grid" else cfg.random)
        summary = Summary()
        per_point = runner.expected_seconds(probed) if probed is not None else None
        if progress:
            print(f"{cfg.name}: " + batch.describe(n_points, per_point, ex.workers if executor == "local" else 1),
                  file=sys.stderr)
        b = batch.Batch(out, "sweep", cfg.name, source, lambda p, r: row(p.label, p.key, r), cfg.keep_timeseries)

        def prepared() -> Iterator[batch.Prepared]:
            for i, p in enumerate(iter_points(cfg)):
                try:
                    scn = scenario.load(base, overrides_for(cfg, p))
                except ScenarioError as exc:
                    yield b.prepare(i, p, exc, str(base))
                    continue
                yield b.prepare(i, p, scn, str(base))

        bar = batch.progress_bar(progress, cfg.name, n_points)

        def on_row(r: dict) -> None:
            summary.add(r)
            if bar is not None:
                bar.set_postfix(failed=summary.failed, invalid=summary.invalid)
                bar.update(1)

        try:
            rows_path = b.run(prepared(), ex, on_row)
        finally:
            if bar is not None:
                bar.close()
        result = summary.result()
        c = b.counts
        result.update(name=cfg.name, base=str(base), points=c.points, distinct=c.distinct, resumed=c.resumed,
                      ran=c.ran, stale=c.stale, stale_reasons=dict(c.stale_reasons))
        outputs.write_json(out / "summary.json", result)
        outputs.write_atomic(out / "summary.md", summary_markdown(result))
        if cfg.plots:
            _plot(rows_path, keys, out)
    finally:
        ex.close()
        if fh is not None:
            fh.close()
    return result


def summary_markdown(s: dict) -> str:
    fr = "-" if s["failure_rate"] is None else (f"{s['failure_rate']:.1%} (95 % CI {s['failure_low']:.1%}-"
                                                f"{s['failure_high']:.1%})")
    kinds = " / ".join(str(s.get(k, 0)) for k in ("violated", "breakdown", "diverged", "rejected", "error"))
    lines = [f"# Sweep `{s['name']}`", "", f"base: `{s['base']}`", "",
             "| runs | invalid | valid | failed (violated / breakdown / diverged / rejected / error) | failure rate |",
             "|---|---|---|---|---|",
             f"| {s['runs']} | {s['invalid']} | {s['valid']} | {s['failed']} ({kinds}) | {fr} |", ""]
    if s.get("errors"):
        lines += [f"{s['errors']} run(s) did not finish (status `failed`, reason in results.csv); "
                  "a restart reruns them.", ""]
    if s.get("outside_domain"):
        lines += [f"{s['outside_domain']} point(s) start outside the controller's domain (its law is undefined "
                  "at the initial state; status `outside_domain`), not counted as runs.", ""]
    if s.get("stale"):
        why = "; ".join(f"{k} ({v})" for k, v in s.get("stale_reasons", {}).items())
        lines += [f"{s['stale']} stored result(s) were not reused and were rerun: {why}.", ""]
    if "rms_e1_mean" in s:
        lines += ["| rms e1 mean (rad) | CVaR 0.5 (rad) | worst (rad) |", "|---|---|---|",
                  f"| {s['rms_e1_mean']:.4g} | {s['rms_e1_cvar50']:.4g} | {s['rms_e1_worst']:.4g} |", ""]
    if s["min_margin"]:
        lines += ["| " + " | ".join(f"min margin {c}" for c in s["min_margin"]) + " |",
                  "|" + "---|" * len(s["min_margin"]),
                  "| " + " | ".join(f"{v:.3f}" for v in s["min_margin"].values()) + " |", ""]
    return "\n".join(lines)
