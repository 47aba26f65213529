"""The ablation table of a suite with ``[benchmark.ablation]``: each named controller against
``benchmark.reference``, per condition and arm, on the failure kinds apart and the tracking.

Per run (a row of results.csv; the runs without metrics, :data:`blf_mujoco.batch.NO_METRICS`, are
left out, as on the rest of the page):

- **q violated**, **q' violated**: the run left abs(q - q_center) <= b1, abs(q') <= b2 at some step
  (``violations_q`` > 0, ``violations_qd`` > 0; each apart, whatever else happened);
- **breakdown**: the law was undefined at some step (a barrier reached, ``breakdown_time``);
- **torque-demand steps**: steps x joints whose command was beyond tau_d (``tau_demand_steps``:
  saturation, which the motor clamps);
- **settled rms e1** (rad): the mean over joints of the rms tracking error after
  ``metrics.settle_time`` (``rms_e1_settled``).

Per cell: the rates k/N with the Clopper-Pearson 95 % interval, the medians with a bootstrap 95 %
interval (:mod:`blf_mujoco.stats`); against the reference, on the seeds both ran: the exact McNemar
test on each event (pairs where only this one / only the reference had it) and the Wilcoxon
signed-rank test on each figure (the median paired difference, this minus the reference); p
Holm-adjusted over the ablation's controllers within each condition, arm and measure.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from blf_mujoco import batch, stats
from blf_mujoco.benchmark.suite import BenchmarkCfg
from blf_mujoco.benchmark.tables import _f, _num

#: The events (a run had it or not): key, heading, and whether a row had it.
EVENTS = (
    ("violated_q", "q violated", lambda r: (_num(r.get("violations_q")) or 0) > 0),
    ("violated_qd", "q' violated", lambda r: (_num(r.get("violations_qd")) or 0) > 0),
    ("breakdown", "breakdown", lambda r: _num(r.get("breakdown_time")) is not None),
)
#: The figures (a number per run): key, heading, the results.csv column.
FIGURES = (
    ("tau_demand", "torque-demand steps", "tau_demand_steps"),
    ("rms_e1_settled", "settled rms e1 (rad)", "rms_e1_settled"),
)
#: How the summary words a significant difference, by measure: (more, less).
_WORDS = {"violated_q": ("leaves the position box more often", "leaves the position box less often"),
          "violated_qd": ("leaves the speed box more often", "leaves the speed box less often"),
          "breakdown": ("breaks down more often", "breaks down less often"),
          "tau_demand": ("has more torque-demand steps", "has fewer torque-demand steps"),
          "rms_e1_settled": ("tracks worse after settling", "tracks better after settling")}


def ablation_conditions(cfg: BenchmarkCfg) -> list[str]:
    """The conditions of the ablation table: ``ablation.conditions``, or every one ([] without a table)."""
    if cfg.ablation is None:
        return []
    return list(cfg.ablation.conditions) or list(cfg.conditions)


def _valid(rs: list[dict]) -> list[dict]:
    return [r for r in rs if r["status"] not in batch.NO_METRICS]


def _cell(rs: list[dict], ref: list[dict] | None) -> dict:
    valid = _valid(rs)
    c: dict[str, Any] = {"runs": len(rs), "valid": len(valid),
                         "outside_domain": sum(r["status"] == "outside_domain" for r in rs),
                         "diverged": sum(r["status"] == "diverged" for r in valid),
                         "rejected": sum(r["status"] == "rejected" for r in valid)}
    for key, _, had in EVENTS:
        k = sum(bool(had(r)) for r in valid)
        c[key], (c[f"{key}_rate"], c[f"{key}_low"], c[f"{key}_high"]) = k, stats.rate(k, len(valid))
    for key, _, col in FIGURES:
        c[f"{key}_median"], c[f"{key}_low"], c[f"{key}_high"] = stats.median_ci([_num(r.get(col)) for r in valid])
    c["pairs"] = 0
    for key, _, _ in EVENTS:
        c[f"{key}_only_this"] = c[f"{key}_only_reference"] = c[f"{key}_p"] = None
    for key, _, _ in FIGURES:
        c[f"{key}_delta"] = c[f"{key}_p"] = None
    if ref is None:
        return c
    mine = {r["seed"]: r for r in valid}
    theirs = {r["seed"]: r for r in _valid(ref)}
    seeds = sorted(set(mine) & set(theirs))
    c["pairs"] = len(seeds)
    if not seeds:
        return c
    for key, _, had in EVENTS:
        c[f"{key}_only_this"], c[f"{key}_only_reference"], c[f"{key}_p"] = stats.mcnemar(
            [bool(had(mine[s])) for s in seeds], [bool(had(theirs[s])) for s in seeds])
    for key, _, col in FIGURES:
        ok = [(x, y) for s in seeds if (x := _num(mine[s].get(col))) is not None
              and (y := _num(theirs[s].get(col))) is not None]
        if ok:
            c[f"{key}_delta"], c[f"{key}_p"] = stats.wilcoxon([x for x, _ in ok], [y for _, y in ok])
    return c


def ablation_table(rows: list[dict], cfg: BenchmarkCfg) -> list[dict]:
    """One entry per ablation condition, arm and controller (the reference first), with the paired
    tests against the reference Holm-adjusted (module docstring); [] without ``[benchmark.ablation]``."""
    if cfg.ablation is None:
        return []
    by: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        by[(r["condition"], r["arm"], r["controller"])].append(r)
    out = []
    for cname in ablation_conditions(cfg):
        for arm in cfg.arms:
            ref = by.get((cname, arm, cfg.reference), [])
            out.append({"condition": cname, "arm": arm, "controller": cfg.reference, **_cell(ref, None)})
            group = [{"condition": cname, "arm": arm, "controller": ctrl, **_cell(by.get((cname, arm, ctrl), []), ref)}
                     for ctrl in cfg.ablation.controllers]
            for key in [k for k, _, _ in EVENTS] + [k for k, _, _ in FIGURES]:
                for c, adj in zip(group, stats.holm([c[f"{key}_p"] for c in group])):
                    c[f"{key}_p_holm"] = adj
            out += group
    return out


def _sig(c: dict, key: str) -> bool:
    p = c.get(f"{key}_p_holm")
    return p is not None and p < stats.ALPHA


def _event(c: dict, key: str, ref: bool) -> str:
    """k/N (interval), or yes/no for a single run; then, against the reference, the discordant
    pairs (only where there are some) and p."""
    if not c["valid"]:
        return "-"
    if c["valid"] == 1:
        text = "yes" if c[key] else "no"
    else:
        text = stats.percent((c[f"{key}_rate"], c[f"{key}_low"], c[f"{key}_high"]), c[key], c["valid"])
    a, b = c[f"{key}_only_this"], c[f"{key}_only_reference"]
    if ref or a is None or a + b == 0:
        return text
    p = c.get(f"{key}_p_holm")
    return (text + f"; +{a} / -{b}" + (f", p {p:.2g}" if p is not None else "")
            + (" **" + ("more" if a > b else "less") + "**" if _sig(c, key) else ""))


def _figure(c: dict, key: str, ref: bool) -> str:
    """The median (interval; the value alone for a single run); then, against the reference, the
    median paired difference (where not 0) and p."""
    if c[f"{key}_median"] is None:
        return "-"
    text = _f(c[f"{key}_median"], "{:.4g}")
    if c["valid"] > 1:
        text += f" ({_f(c[f'{key}_low'], '{:.4g}')}-{_f(c[f'{key}_high'], '{:.4g}')})"
    d, p = c[f"{key}_delta"], c.get(f"{key}_p_holm")
    if ref or d is None or (d == 0 and p is None):
        return text
    return (text + f"; {d:+.3g}" + (f", p {p:.2g}" if p is not None else "")
            + (" **" + ("more" if d > 0 else "less") + "**" if _sig(c, key) else ""))


def section(cfg: BenchmarkCfg, table: list[dict]) -> list[str]:
    """The page's ablation section (Markdown lines); [] without ``[benchmark.ablation]``."""
    if cfg.ablation is None:
        return []
    ref = cfg.reference
    names = ", ".join(f"`{c}`" for c in cfg.ablation.controllers)
    lines = [f"## Ablation: {names} against `{ref}`", ""]
    if cfg.ablation.description:
        lines += [cfg.ablation.description, ""]
    lines += [
        "Per run: **q violated** / **q' violated**, the realised state left abs(q - q_center) <= b1 / abs(q') <= b2 at some",
        "step (each apart); **breakdown**, the law was undefined at some step (a barrier reached; the run goes on",
        "under its fallback); **torque-demand steps**, steps x joints whose command was beyond tau_d (the motor",
        "clamps it); **settled rms e1**, the mean over joints of the rms tracking error after `metrics.settle_time`.",
        "Events: k/N (Clopper-Pearson 95 %), yes/no for a single run; figures: the median over seeds (bootstrap",
        f"95 %), the value for a single run. Each row against `{ref}` on the same seeds: for an event, `+a / -b`",
        f"are the pairs where only this one / only `{ref}` had it (where there are some), p of the exact McNemar",
        "test; for a figure, the median paired difference (this minus the reference; where not 0), p of the",
        "Wilcoxon signed-rank test; p Holm-adjusted over the ablation's controllers within each condition, arm",
        f"and measure; **more** / **less**: significant at {stats.ALPHA:g}. A deterministic condition runs once: its",
        "rows are single runs, without a test.",
        "Source: `blf_mujoco/benchmark/ablation.py`; every figure is in the run folder's `ablation.csv`.", ""]
    get = {(c["condition"], c["arm"], c["controller"]): c for c in table}
    head = "| controller | runs | " + " | ".join(h for _, h, _ in EVENTS) + " | " + " | ".join(h for _, h, _ in FIGURES) + " |"
    for cname in ablation_conditions(cfg):
        for arm in cfg.arms:
            lines += [f"### `{cname}` on `{arm}`", "", head, "|---|---|" + "---|" * (len(EVENTS) + len(FIGURES))]
            for ctrl in [ref, *cfg.ablation.controllers]:
                c = get.get((cname, arm, ctrl))
                if c is None:
                    continue
                is_ref = ctrl == ref
                stopped = ", ".join(f"{c[s]} {s}" for s in ("diverged", "rejected") if c[s])
                runs = f"{c['valid']}" + (f" ({stopped})" if stopped else "") + (
                    f", +{c['outside_domain']} outside domain" if c["outside_domain"] else "")
                lines.append(f"| `{ctrl}`{' (reference)' if is_ref else ''} | {runs} | "
                             + " | ".join(_event(c, k, is_ref) for k, _, _ in EVENTS) + " | "
                             + " | ".join(_figure(c, k, is_ref) for k, _, _ in FIGURES) + " |")
            lines.append("")
    lines += [f"### What each change does, against `{ref}` (Holm p < {stats.ALPHA:g})", ""]
    found = False
    for c in table:
        if c["controller"] == ref:
            continue
        parts = []
        for key, _, _ in EVENTS:
            if _sig(c, key):
                more = c[f"{key}_only_this"] > c[f"{key}_only_reference"]
                parts.append(f"{_WORDS[key][0 if more else 1]} ({c[f'{key}_only_this']} vs "
                             f"{c[f'{key}_only_reference']} discordant pairs, p {c[f'{key}_p_holm']:.2g})")
        for key, _, _ in FIGURES:
            if _sig(c, key):
                d = c[f"{key}_delta"]
                word = _WORDS[key][0] if d > 0 else _WORDS[key][1] if d < 0 else f"differs in {key}"
                parts.append(f"{word} (median paired difference {d:+.3g}, "
                             f"p {c[f'{key}_p_holm']:.2g})")
        if parts:
            found = True
            lines.append(f"- `{c['controller']}` on `{c['arm']}`, `{c['condition']}`: " + "; ".join(parts) + ".")
    if not found:
        lines.append("none.")
    lines.append("")
    return lines
