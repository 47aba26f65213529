"""The tables: per condition, arm and controller, k/N failures with Clopper-Pearson intervals,
bootstrap medians, CVaR and the paired tests against the reference (:mod:`blf_mujoco.stats`)."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blf_mujoco import batch, outputs, stats
from blf_mujoco.benchmark.suite import BenchmarkCfg

if TYPE_CHECKING:
    from blf_mujoco.benchmark.suite import Cell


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
