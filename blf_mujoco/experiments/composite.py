"""Does the network learn f? The paper's update (29) against Slotine-Li composite adaptation and
Pan-Yu composite learning (docs/composite.md), per period of the reference, on every shipped arm
with a periodic reference.

    python -m blf_mujoco.experiments.composite [--docs DIR] [--periods P] [--points N]

writes ``DIR/composite.md`` (default ``docs``) and its figures in ``DIR/figures/composite/``; every
number on the page comes from this run. Per arm, four controllers built as ``blf-mujoco compare``
builds them: ``blf_lwnn`` (the scenario's BLF gains and LWNN, the paper's update), ``blf_composite``
(the same plus the instantaneous prediction-error term of composite adaptation, (C4)),
``blf_composite_learning`` (the same plus Pan-Yu's interval-excitation term, (P5); Python engine)
and ``ctc_oracle`` (computed torque with the plant's exact
model: the tracking an exact model gives, an upper bound only). Each runs ``P`` periods (default 6)
with ``[metrics.learning]`` on (``N`` held-out points, default 4096; blf_mujoco/learning.py), so the
page scores learning on the trajectory and off it.

Every claim the page makes about the updates is counted per period by :func:`claim_counts` from
the runs' metrics (no period is chosen for it): how many arms satisfy it at each period, and which
do not.
"""

from __future__ import annotations

import argparse
import datetime
import math
import platform
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from blf_mujoco import compare, outputs, plots, presets, runner, scenario  # noqa: E402

#: Every shipped scenario with a periodic reference and a BLF + LWNN controller.
ARMS = ["paper_one_link_corrected", "two_link_sine", "serial_arm4_sine", "panda_sine", "panda_model_error",
        "xarm7_sine", "ur5_sine"]
CONTROLLERS = ["blf_lwnn", "blf_composite", "blf_composite_learning", "ctc_oracle"]
LEARNERS = ["blf_lwnn", "blf_composite", "blf_composite_learning"]
COMPOSITES = ["blf_composite", "blf_composite_learning"]  # the updates the claims are made of
LABEL = {"blf_lwnn": "paper (29)", "blf_composite": "composite adaptation (C4)",
         "blf_composite_learning": "composite learning (P5)", "ctc_oracle": "ctc_oracle (ORACLE)"}
TARGET_RATIO = 0.1  # the goal: rms(f - f_hat) / rms(f) <= 0.1 (the issue: by the third period)
TARGET_TRACKING = 3.0  # and rms e1 within 3x of the oracle
POINTS = 4096  # [metrics.learning] points: a grid of 64^2 (one link), 8^4 (two links), else Halton


def _period(name: str) -> float:
    return runner.build(scenario.resolve(scenario.load(name))).reference.period()


def run_arm(name: str, periods: int, points: int = POINTS) -> dict:
    P = _period(name)
    scn = scenario.load(name, [f"sim.t_end={periods * P!r}", f"metrics.settle_time={2 * P!r}",
                               f"metrics.learning={{points={points}}}"])
    out = {"period": P, "runs": {}, "gains": {}}
    for e in compare.entries(scn, CONTROLLERS):
        t0 = time.perf_counter()
        _, r = runner.run_scenario(e.scn, None)
        m = r.metrics
        m["_wall"] = time.perf_counter() - t0
        c = e.res.controller.model_dump()
        m["_composite"] = c.get("approximator", {}).get("composite")
        for k in ("lambda1", "lambda2", "kp", "kd"):
            if k in c:
                out["gains"][k] = float(np.max(c[k]))
        out["runs"][e.name] = m
    return out


# ----------------------------------------------------------------------------- the claims, per period
def _at(m: dict, key: str, p: int) -> float:
    """m[key][p], or NaN where the run has no such period (a breach ends it early) or key."""
    v = m.get(key)
    return float(v[p]) if v is not None and p < len(v) and v[p] is not None else math.nan


def _e1_at(m: dict, p: int) -> float:
    v = m.get("rms_e1_by_period")
    return float(max(v[p])) if v is not None and p < len(v) else math.nan


def _key(key: str, who: str | None = None, scale: float = 1.0):
    """The value of ``key`` at period p of update c (or of controller ``who``), times ``scale``."""
    return lambda runs, c, p: scale * _at(runs.get(who or c, {}), key, p)


def _track(who: str | None = None, scale: float = 1.0):
    return lambda runs, c, p: scale * _e1_at(runs.get(who or c, {}), p)


def _held_out(who: str | None = None):
    """The held-out f ratio, NaN (undecided) where the set identifies no parameter of that run
    (f_hat = 0 over the whole set: the ratio is 1 whatever was learned on the trajectory)."""
    def value(runs, c, p):
        m = runs.get(who or c, {})
        ok = _at(m, "learning_identified_fraction_by_period", p) > 0
        return _at(m, "learning_f_ratio_by_period", p) if ok else math.nan
    return value


def _level(v: float):
    return lambda runs, c, p: v


#: (the claim, its left side, "<=" or "<", its right side): each side a value of arm ``runs``, update
#: ``c``, period ``p`` (0-based). A NaN on either side (a missing period or key) is undecided.
CLAIMS = [
    (f"rms(f - f_hat) / rms(f) <= {TARGET_RATIO:g}", _key("f_tilde_ratio_by_period"), "<=", _level(TARGET_RATIO)),
    (f"rms(f_u - f_hat) / rms(f_u) <= {TARGET_RATIO:g}", _key("f_u_tilde_ratio_by_period"), "<=",
     _level(TARGET_RATIO)),
    ("lower f ratio than the paper's update", _key("f_tilde_ratio_by_period"), "<",
     _key("f_tilde_ratio_by_period", "blf_lwnn")),
    ("lower f_u ratio than the paper's update", _key("f_u_tilde_ratio_by_period"), "<",
     _key("f_u_tilde_ratio_by_period", "blf_lwnn")),
    ("better tracking (worst-joint rms e1) than the paper's update", _track(), "<", _track("blf_lwnn")),
    (f"tracking within {TARGET_TRACKING:g}x of the oracle", _track(), "<=", _track("ctc_oracle", TARGET_TRACKING)),
    ("lower held-out f ratio than the paper's update (off the trajectory)", _held_out(), "<",
     _held_out("blf_lwnn")),
]


def claim_counts(results: dict, learner: str, periods: int) -> list[tuple[str, list[tuple]]]:
    """Per claim of :data:`CLAIMS`, per period p = 1..``periods``: (arms that satisfy it, arms that
    do not, arms undecided: a value missing or NaN), all from the runs' metrics."""
    out = []
    for text, lhs, op, rhs in CLAIMS:
        row = []
        for p in range(periods):
            yes, no, und = [], [], []
            for name, data in results.items():
                x, y = lhs(data["runs"], learner, p), rhs(data["runs"], learner, p)
                if not (np.isfinite(x) and np.isfinite(y)):
                    und.append(name)
                elif (x <= y) if op == "<=" else (x < y):
                    yes.append(name)
                else:
                    no.append(name)
            row.append((yes, no, und))
        out.append((text, row))
    return out


def _count_cell(cell: tuple, n: int) -> str:
    yes, no, und = cell
    s = f"{len(yes)}/{n}"
    if no:
        s += " (not: " + ", ".join(no) + ")"
    if und:
        s += " (undecided: " + ", ".join(und) + ")"
    return s


def _summary(row: list[tuple], n: int) -> str:
    """One line of a claim's per-period counts: "k1, k2, ... of n"; where all n hold."""
    ks = [len(c[0]) for c in row]
    allp = [str(p + 1) for p, k in enumerate(ks) if k == n]
    where = (f"all {n} at every period" if len(allp) == len(ks) else
             f"all {n} at period{'s' if len(allp) > 1 else ''} {', '.join(allp)} only" if allp else
             f"all {n} at no period")
    return f"{', '.join(map(str, ks))} of {n} (periods 1-{len(ks)}): {where}"


def _pooled(v) -> float:
    """rms over joints of a per-joint rms (equal counts per joint)."""
    a = np.asarray(v, dtype=float) if v is not None else np.array([math.nan])
    return float(np.sqrt(np.mean(a * a)))


#: The gain study: one arm, the preset's bandwidth, these gains (1/s).
GAIN_ARM = "paper_one_link_corrected"
GAINS = [20.0, 100.0, 500.0, 1000.0]


def gain_study(periods: int) -> list[dict]:
    """Composite adaptation on GAIN_ARM at each gain: the torque constraint, f_u and tracking."""
    P = _period(GAIN_ARM)
    rows = []
    for g in GAINS:
        scn = scenario.load(GAIN_ARM, [f"sim.t_end={min(periods, 3) * P!r}", f"metrics.settle_time={2 * P!r}",
                                       f"controller.approximator.composite={{gain={g!r}, "
                                       f"bandwidth={compare.COMPOSITE_BANDWIDTH!r}}}"])
        _, r = runner.run_scenario(scn, None)
        m = r.metrics
        s = r.series
        over = np.flatnonzero(np.any(np.abs(s["tau_cmd"]) > scenario.resolve(scn).tau_d, axis=1))
        rows.append({"gain": g, "status": m["status"], "tau_steps": int(len(over)),  # metrics.violations has no "tau" key any more
                     "t_first": float(s["t"][over[0]]) if len(over) else None,
                     "t_last": float(s["t"][over[-1]]) if len(over) else None,
                     "max_tau": max(m["max_abs_tau"]), "f_u": m["f_u_tilde_ratio_by_period"][-1],
                     "e1": _e1(m)[-1]})
    return rows


def _e1(m: dict) -> list[float]:
    """rms e1 per period, the worst joint (rad)."""
    return [max(v) for v in m["rms_e1_by_period"]]


def _fmt(v, digits=3) -> str:
    if v is None or not np.isfinite(v):
        return "n/a"
    return f"{v:.{digits}g}"


def _figure(name: str, data: dict, figdir: Path) -> Path:
    runs = data["runs"]
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.6))
    for c, style, color in (("blf_lwnn", "o-", "C0"), ("blf_composite", "s-", "C1"),
                            ("blf_composite_learning", "^-", "C2")):
        m = runs[c]
        p = np.arange(1, len(m["rms_e1_by_period"]) + 1)
        ax[0].semilogy(p, m["f_tilde_ratio_by_period"], style, color=color, label=f"{LABEL[c]}: f")
        ax[0].semilogy(p, m["f_u_tilde_ratio_by_period"], style[0] + "--", color=color, mfc="none",
                       label=f"{LABEL[c]}: f_u")
        ax[1].semilogy(p, _e1(m), style, color=color, label=LABEL[c])
        ax[2].semilogy(p, m["param_change_by_period"], style, color=color, label=LABEL[c])
        h = m.get("learning_f_ratio_by_period", [])
        ax[3].plot(np.arange(1, len(h) + 1), h, style, color=color, label=f"{LABEL[c]}: held-out f ratio")
        d = np.array(m.get("learning_theta_distance_by_period", []), dtype=float)
        if np.any(np.isfinite(d)):
            ax[3].plot(np.arange(1, len(d) + 1), d, style[0] + "--", color=color, mfc="none",
                       label=f"{LABEL[c]}: theta distance")
    o = runs["ctc_oracle"]
    ax[1].semilogy(np.arange(1, len(o["rms_e1_by_period"]) + 1), _e1(o), "k:", label=LABEL["ctc_oracle"])
    ax[0].axhline(TARGET_RATIO, color="grey", lw=0.8)
    ax[0].set_title("on the trajectory: rms(f - f_hat) / rms(f)")
    ax[1].set_title("rms e1 per period, worst joint (rad)")
    ax[2].set_title("||theta(end) - theta(start)|| / ||theta(end)||")
    ax[3].set_title("held-out: f ratio (solid), theta distance (dashed)")
    for a in ax:
        a.set_xlabel("period")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=6)
    fig.suptitle(name)
    fig.tight_layout()
    path = figdir / f"{name}.png"
    plots.save(fig, path)
    return path


def claim_tables(results: dict, periods: int, learners: list[str]) -> list[str]:
    """The page's headline lines for each update: per claim its counts per period
    (:func:`claim_counts`), as a list and as a table naming the arms that fail."""
    n, L = len(results), []
    for c in learners:
        counts = claim_counts(results, c, periods)
        L += [f"**{LABEL[c]}** (`{c}`), arms satisfying each claim, by period:", ""]
        L += [f"- {text}: {_summary(row, n)};" for text, row in counts]
        L += ["", "| claim | " + " | ".join(f"period {p + 1}" for p in range(periods)) + " |",
              "|---|" + "---|" * periods]
        L += ["| " + text + " | " + " | ".join(_count_cell(cell, n) for cell in row) + " |" for text, row in counts]
        L.append("")
    return L


def _claims_section(results: dict, periods: int) -> list[str]:
    n = len(results)
    L = [f"## Headline: every claim at every period ({periods} periods run, {n} arms)",
         "",
         "Each claim below is counted at **each** period of the reference by `claim_counts` "
         "(`blf_mujoco/experiments/composite.py`) from the runs' per-period metrics; no period is chosen "
         "for it. The issue states the goal (ratio <= 0.1, tracking within 3x of the oracle) for the third "
         "period; the counts say where it holds and where it does not. Ratios are rms(f - f_hat) / rms(f) "
         "and rms(f_u - f_hat) / rms(f_u) over the period's trajectory, all joints pooled; tracking is the "
         "worst joint's rms e1 in the period; the held-out ratio is that of `[metrics.learning]` at the "
         "period's end ([below](#learning-off-the-trajectory)). \"k/n (not: ...)\" names the arms that do "
         "not satisfy it; undecided: a value missing (a run that ended early) or null, and for the held-out "
         "claim a set that identifies no parameter of the update (f_hat = 0 on the whole set, the ratio 1 "
         "whatever was learned).", ""]
    L += claim_tables(results, periods, COMPOSITES)
    last = [results[a]["runs"][c]["param_change_by_period"][-1] for a in results for c in LEARNERS
            if results[a]["runs"][c].get("param_change_by_period")]
    g = {k: sorted({d["gains"].get(k) for d in results.values() if d["gains"].get(k) is not None})
         for k in ("lambda1", "lambda2", "kp", "kd")}
    L += ["Why tracking stays far from the oracle on most arms although f_hat is learned along the "
          f"trajectory: the oracle cancels f exactly with kp = {_fmt(max(g['kp']))}, kd = {_fmt(max(g['kd']))} "
          f"(the `ctc_oracle` preset), while the BLF law keeps each scenario's gains (lambda1 "
          f"{', '.join(_fmt(v) for v in g['lambda1'])}, lambda2 {', '.join(_fmt(v) for v in g['lambda2'])} "
          "1/s over the arms; per arm in its heading) and the residual f_u - f_hat still drives e1 through "
          "them. A local linear model per field cannot fit f exactly over the region a field covers, so the "
          f"parameters keep moving with the state: the last period's parameter change is {_fmt(min(last), 2)} "
          f"to {_fmt(max(last), 2)} over the arms and updates (none is 0).", ""]
    return L


def _pair_rows(results: dict, periods: int, key: str, digits: int, bracket: str, with_set: bool = False) -> list[str]:
    """One table row per arm and update: ``key`` at each period's end, ``bracket`` in brackets
    (2 digits); ``with_set``: the held-out set's column after the arm's."""
    rows = []
    for name, data in results.items():
        for c in LEARNERS:
            m = data["runs"][c]
            held = f" {m.get('learning_set', 'n/a')} |" if with_set else ""
            rows.append(f"| `{name}` |{held} {LABEL[c]} | " + " | ".join(
                f"{_fmt(_at(m, key, p), digits)} ({_fmt(_at(m, bracket, p), 2)})" for p in range(periods)) + " |")
    return rows


def _learning_section(results: dict, periods: int) -> list[str]:
    cols = " | ".join(f"period {p + 1}" for p in range(periods))
    L = ["## Learning off the trajectory", "",
         "The ratios above are measured where the arm went. With `[metrics.learning]` on "
         "(docs/outputs.md#learning-off-the-trajectory, `blf_mujoco/learning.py`) each run also scores "
         "f_hat at the end of every period on a fixed held-out set over the whole constraint box D (a full "
         "grid for one or two joints, else scrambled Halton points; the set is named per arm below), "
         "against the plant's true f; the least-squares best fit theta* of the same approximator with its "
         "current fields over that set (inside the projection box (30)) gives the floor, what the "
         "approximator could do; and ||P (theta - theta*)|| / ||P theta*|| is the distance of theta to "
         "it in the parameter directions the set identifies (P onto the row space of the design matrix; "
         "the identified fraction is that share of the parameters; null where the set identifies none).",
         "",
         "Held-out f ratio rms(f - f_hat) / rms(f) at the end of each period, and in brackets the floor "
         "rms(f - Phi theta*) / rms(f):", "",
         f"| arm | held-out set | update | {cols} |", "|---|---|---|" + "---|" * periods]
    L += _pair_rows(results, periods, "learning_f_ratio_by_period", 3, "learning_floor_ratio_by_period", with_set=True)
    L += ["", "Distance of theta to the best fit, ||P (theta - theta*)|| / ||P theta*||, and in brackets "
          "the identified fraction of the parameters:", "",
          f"| arm | update | {cols} |", "|---|---|" + "---|" * periods]
    L += _pair_rows(results, periods, "learning_theta_distance_by_period", 2, "learning_identified_fraction_by_period")
    blind = [a for a, d in results.items()
             if all(not np.any(np.asarray(d["runs"][c].get("learning_identified_fraction_by_period") or [0.0]) > 0)
                    for c in LEARNERS)]
    L += [""]
    if blind:
        L += [f"On {', '.join(f'`{a}`' for a in blind)} the held-out set identifies no parameter at any "
              "period (identified fraction 0 for every update): none of its points lies inside a receptive "
              "field the network allocated along its trajectory (a field covers a ball of radius mu in the "
              "normalised 2n-dimensional box, a vanishing share of it in 8 to 14 dimensions), so f_hat = 0 "
              "there and the held-out ratio is 1, the distance is null, and nothing off the trajectory is "
              "learned or can be measured over D by this set. That is the metric's answer, not a failure of "
              "the run: it says the trajectory ratios of these arms hold on the trajectory only.", ""]
    L += ["**What parameter change shows, and what it does not.** `param_change_by_period` is "
          "||theta(end) - theta(start)|| / ||theta(end)|| over a period: it says how much theta moved, "
          "not where to. A value near 0 can mean theta settled at the best fit, or that learning stopped "
          "(an update whose gain is spent, a projection at its bound, an unexcited field); a value that "
          "stays large, as here, can be a local model following the state along the trajectory while the "
          "fit over D is as good as it gets. Convergence is the distance to theta*, which needs a set "
          "that identifies the parameters: where the identified fraction is 0 the runs say nothing of "
          "convergence, whatever the parameter change.", "",
          "Excitation over each period (per arm below): per field the Gram matrix G_k = sum dt Psi_k "
          "Psi_k^T of its regressor along the trajectory: the fields visited, those with G_k of full rank "
          "(every direction of the field's local model excited in the period: Pan and Yu's interval "
          "excitation), and the median over the visited fields of lambda_min(G_k) / T. Composite learning "
          "also reports its own stored excitation (sigma_min of each field's Q_k at its best time) at the "
          "end of the run (not per period).", ""]
    return L


def _true_m_section(results: dict) -> list[str]:
    keys = ("rms_f_tilde_settled", "rms_f_tilde_eff_settled", "rms_f_tilde_eff_true_m_settled",
            "rms_f_u_tilde_eff_settled")
    differ, same = [], []
    for name, data in results.items():
        d = any(not np.allclose(data["runs"][c].get(keys[1], [math.nan]), data["runs"][c].get(keys[2], [math.nan]),
                                rtol=1e-9, atol=0.0) for c in LEARNERS)
        (differ if d else same).append(name)
    L = ["## The effective estimate with the true M", "",
         "e3 carries part of f (docs/errata.md#o2): e2' sees f - f_hat + M^-1 e3, so the loop's effective "
         "estimate is f_hat - M^-1 e3. `rms_f_tilde_eff_settled` takes M^-1 e3 with the controller's "
         "nominal M_n (`minv_e3`), which is wrong under model error; `rms_f_tilde_eff_true_m_settled` takes "
         "it with the plant's true M (`minv_e3_true`, scoring only). Settled (the third period on: "
         "`metrics.settle_time` = 2 periods), joints pooled, rad/s^2.", "",
         f"They are equal (to 1e-9) on {', '.join(f'`{a}`' for a in same) or 'no arm'} (no model error)"
         + (f"; they differ on {', '.join(f'`{a}`' for a in differ)}:" if differ else "."), ""]
    if differ:
        L += ["| arm | update | rms(f - f_hat) | rms(f - (f_hat - M_n^-1 e3)) | rms(f - (f_hat - M^-1 e3)) (true M) | "
              "rms(f_u - (f_hat - M_n^-1 e3)) |", "|---|---|---|---|---|---|"]
        for name in differ:
            for c in LEARNERS:
                m = results[name]["runs"][c]
                L.append(f"| `{name}` | {LABEL[c]} | " + " | ".join(_fmt(_pooled(m.get(k))) for k in keys) + " |")
        L += ["", "With the true M the effective estimate still leaves (M^-1 - M_n^-1) tau_r, which the "
              "law's torque adds to q'' under model error; against f_u (last column) the nominal reading is "
              "the consistent one (docs/outputs.md)."]
    return L


def _arm_section(name: str, data: dict) -> list[str]:
    runs = data["runs"]
    comp = runs["blf_composite"]["_composite"]
    cl = runs["blf_composite_learning"]
    g = data["gains"]
    a, b, c, o = runs["blf_lwnn"], runs["blf_composite"], cl, runs["ctc_oracle"]
    L = ["", f"### `{name}` (period {data['period']:.4g} s; composite gain {comp['gain']:g} 1/s, "
             f"bandwidth {comp['bandwidth']:g} rad/s; lambda1 {_fmt(g.get('lambda1'))}, lambda2 "
             f"{_fmt(g.get('lambda2'))}; oracle kp {_fmt(g.get('kp'))}, kd {_fmt(g.get('kd'))})", "",
         f"![{name}: per period](figures/composite/{name}.png)", "",
         "| period | f ratio, paper | f ratio, adaptation | f ratio, learning | f_u ratio, paper | "
         "f_u ratio, adaptation | f_u ratio, learning | rms e1 paper | rms e1 adaptation | rms e1 learning | "
         "rms e1 oracle | param change paper | param change adaptation | param change learning |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in range(len(a["rms_e1_by_period"])):
        L.append("| " + " | ".join([str(p + 1)] + [_fmt(_at(m, k, p)) for k in ("f_tilde_ratio_by_period",
                                                                               "f_u_tilde_ratio_by_period")
                                                   for m in (a, b, c)]
                                   + [_fmt(_e1_at(m, p)) for m in (a, b, c, o)]
                                   + [_fmt(_at(m, "param_change_by_period", p), 2) for m in (a, b, c)]) + " |")
    L += ["", f"Off the trajectory ({a.get('learning_set', 'n/a')}, {a.get('learning_points', 'n/a')} points; "
              f"f_u0 = M_n^-1 (qfrc_passive - qfrc_bias), equal to f without model error):", "",
          "| period | update | held-out f ratio | held-out f_u0 ratio | floor | theta distance | identified "
          "fraction | fields visited | full rank | median lambda_min / T |", "|---|---|---|---|---|---|---|---|---|---|"]
    for p in range(len(a["rms_e1_by_period"])):
        for m, cc in ((a, "blf_lwnn"), (b, "blf_composite"), (c, "blf_composite_learning")):
            v = [_at(m, k, p) for k in ("learning_f_ratio_by_period", "learning_f_u0_ratio_by_period",
                                         "learning_floor_ratio_by_period", "learning_theta_distance_by_period",
                                         "learning_identified_fraction_by_period",
                                         "excitation_fields_visited_by_period", "excitation_fields_full_rank_by_period",
                                         "excitation_lambda_min_median_by_period")]
            L.append(f"| {p + 1} | {LABEL[cc]} | " + " | ".join(
                [_fmt(x) for x in v[:3]] + [_fmt(x, 2) for x in v[3:5]] + [_fmt(x, 4) for x in v[5:7]] + [_fmt(v[7])])
                + " |")
    L += ["", f"Composite learning's stored excitation at the end of the run: {cl.get('ie_fields_excited', 0)} of "
              f"{cl.get('ie_fields_stored', 0)} fields interval-excited (sigma_min(Q_k) >= "
              f"{_fmt(cl.get('ie_level'))}; largest {_fmt(cl.get('ie_sigma_min_max'))}, median "
              f"{_fmt(cl.get('ie_sigma_min_median'))})."]
    return L


def page(results: dict, gains: list[dict], periods: int, command: str, wall: float, docs: Path) -> str:
    gain, bw = compare.COMPOSITE_GAIN, compare.COMPOSITE_BANDWIDTH
    L = [outputs.generated_marker("experiments"),
         "# Does the network learn f? Composite adaptation and composite learning against the paper's update",
         "",
         f"Generated by `{command}` in {wall:.0f} s on {platform.machine()} ({platform.python_version()}, "
         f"MuJoCo {mujoco.__version__}), {datetime.date.today().isoformat()}. Every number here comes from that run.",
         "",
         "Composite adaptation (Slotine & Li, \"Composite adaptive control of robot manipulators\", "
         "Automatica 25(4), 1989) is an option of the LWNN and the RBF network, not in the paper (the paper's "
         "update stays the default). It adds to the update (29) a term driven by a *prediction error*: both "
         "sides of q'' = f + M_n^-1 tau_a go through the same first-order filter lambda_f / (s + lambda_f), so "
         "the filtered acceleration comes from q' alone, and the error between the filtered q'' and the "
         "network's filtered *instantaneous* prediction drives a normalised gradient step, under the same "
         "projection (30):",
         "",
         "    q''_f = H[q''] = lambda_f (q' - v_f),  b_f = H[M_n^-1 tau_a],  Psi_f = H[Psi]   (f_hat = theta^T Psi)",
         "    eps   = q''_f - b_f - theta^T Psi_f",
         "    theta' = Proj(eta Psi xi^T + gain Psi_f eps^T / (1 + ||Psi_f||^2))",
         "",
         "```toml",
         "[controller.approximator.composite]   # in a [controller.approximator] of kind lwnn or rbf",
         "gain = 100.0       # 1/s; gain * dt <= 1 (the normalised step then never overshoots)",
         "bandwidth = 50.0   # rad/s, lambda_f; bandwidth * dt <= 0.5",
         "```",
         "",
         "The discretisation, the filters' start and why the bounds are what they are are in the docstring of "
         "`blf_mujoco/approximators/composite.py`; the `blf_composite` compare and benchmark preset is the "
         f"scenario's LWNN with gain {gain:g} 1/s and bandwidth {bw:g} rad/s. `tests/test_composite.py` shows that "
         "the discrete scheme identifies a constant f exactly (no bias from the filters), that the options are "
         "validated, and that the compiled and Python engines give the same run.",
         "",
         "Composite *learning* (Pan & Yu, Automatica 89, 2018; IEEE TAC 61(9), 2016) is another option of "
         "the LWNN: the prediction error is built from each field's *integrated* excitation Q_k = int "
         "Psi_f,k Psi_f,k^T and N_k = int Psi_f,k y_f^T (exponential forgetting), kept at the time of the "
         "largest sigma_min(Q_k) (interval excitation), and -kappa (Q_k theta_k - N_k) joins (29) under (30); "
         "the equations (P1)-(P5), the choice of a local least-squares regressor per field and of the "
         "forgetting window are in the docstring of `blf_mujoco/approximators/composite_learning.py`. Preset "
         f"`blf_composite_learning`: kappa {presets.CL_KAPPA:g} 1/s, bandwidth {presets.CL_BANDWIDTH:g} rad/s, "
         f"forgetting {presets.CL_FORGETTING:g} 1/s; it runs in the Python engine only. Per receptive field k, "
         "with y_f = q''_f - b_f from the filters above and phi_f,k = H[phi_k]:",
         "",
         "    Q_k = int exp(-l (t - s)) l wbar_k phi_f,k phi_f,k^T ds,   N_k = int exp(-l (t - s)) l wbar_k phi_f,k y_f^T ds",
         "    t_e,k = the time of the largest sigma_min(Q_k) so far",
         "    theta_k' = Proj(eta wbar_k phi_k xi^T - kappa (Q_k(t_e) theta_k - N_k(t_e)))",
         "",
         "`tests/test_update_law.py` shows that it identifies a linear f exactly with overlapping fields, that "
         "theta converges to the stored pair's least-squares fit, and that the stored pair is that of the "
         "largest sigma_min; `metrics.json` reports its stored excitation at the end of the run "
         "(`ie_fields_stored`, `ie_fields_excited`, `ie_sigma_min_max`, `ie_sigma_min_median`).",
         "",
         "```toml",
         "[controller.approximator.composite_learning]   # in a [controller.approximator] of kind lwnn",
         "kappa = 20.0        # 1/s, gain of -kappa (Q theta - N)",
         "bandwidth = 50.0    # rad/s, lambda_f; bandwidth * dt <= 0.5",
         "forgetting = 0.5    # 1/s, the window's rate; forgetting * dt <= 0.5",
         "ie_level = 1e-3     # reported only: sigma_min(Q_k) at or above it counts as interval-excited",
         "```",
         "",
         "## What f_hat can learn: f, or f_u",
         "",
         "The controller's model is its nominal M_n. What its torque does, as far as it knows, is M_n^-1 tau_a; "
         "the rest of the acceleration is **f_u = q'' - M_n^-1 tau_a = f + (M^-1 - M_n^-1) tau_a**. That is what "
         "composite adaptation and learning (and, through xi, the paper's update) drives f_hat toward along the "
         "trajectory (a target, not a shown convergence: see [below](#learning-off-the-trajectory)). Without model error "
         "f_u = f. With the 20 % model error of `panda_model_error` (plant 1.2 x heavier), f_u is about 1.2 f "
         "(the gravity torque is 1.2 x what M_n^-1 expects), so even a perfect f_hat = f_u leaves "
         "rms(f - f_hat) / rms(f) near 0.2: the goal \"<= 0.1 against f\" cannot be met by any learner "
         "that uses the nominal model, and the page reports both ratios. The metrics are "
         "`f_tilde_ratio_by_period` (against f) and `f_u_tilde_ratio_by_period` (against f_u), joints pooled; "
         "`rms_f_u_tilde_settled` per joint; the recorded columns `qdd` (the plant's q'' without the "
         "disturbance) and `minv_tau` (M_n^-1 tau_a) give f_u = qdd - minv_tau (docs/outputs.md).",
         ""]
    L += _claims_section(results, periods)
    L += _learning_section(results, periods)
    L += _true_m_section(results)
    L += ["",
          "## Cost per step",
          "",
          "Wall time per control step of this page's runs (their `wall_time_s` / `steps`; the engine each "
          "ran in: composite learning runs in the Python engine only). These runs have `[metrics.learning]` "
          "on, and its scoring (the excitation sums per block of rows, a least squares over the held-out "
          "set at each period's end when the fields changed) is inside the loop's wall time: it is most of "
          "it where the set is large and the fields many (`two_link_sine`: a grid of 8^4 points); "
          "`python bench/update_law.py` times the control step alone, all updates in the Python engine:",
          "",
          "| arm | " + " | ".join(LABEL[c] for c in LEARNERS) + " |",
          "|---|" + "---|" * len(LEARNERS)]
    for name, data in results.items():
        L.append(f"| `{name}` | " + " | ".join(
            f"{1e6 * data['runs'][c]['wall_time_s'] / data['runs'][c]['steps']:.1f} us ({data['runs'][c]['engine']})"
            for c in LEARNERS) + " |")
    L += ["",
          "## The gain: faster learning is not free",
          "",
          f"`{GAIN_ARM}`, bandwidth {compare.COMPOSITE_BANDWIDTH:g} rad/s, {min(periods, 3)} periods; the last "
          "period's f_u ratio and worst-joint rms e1, and the steps where the commanded torque exceeded tau_d:",
          "",
          "| gain (1/s) | status | steps with \\|tau_cmd\\| > tau_d | when (s) | max \\|tau_cmd\\| (N m) | f_u ratio | rms e1 (rad) |",
          "|---|---|---|---|---|---|---|"]
    for g in gains:
        when = f"{g['t_first']:.3f} - {g['t_last']:.3f}" if g["t_first"] is not None else ""
        L.append(f"| {g['gain']:g} | {g['status']} | {g['tau_steps']} | {when} | {g['max_tau']:.4g} | "
                 f"{_fmt(g['f_u'])} | {_fmt(g['e1'])} |")
    L += ["",
          "At a high gain the network learns gravity within a few tens of milliseconds, while e3, which had "
          "integrated xi to hold the arm up while f_hat was still 0, is still large: for a moment both carry "
          "gravity and tau_r + e3 passes tau_d (the motor clamps it). |e3| < k3 holds throughout, but "
          "tau_r = M_n(-lambda2 e2 - f_hat - s) moves with f_hat, and nothing in the law keeps tau_r + e3 "
          "inside tau_d while e3 unwinds. The `blf_composite` preset uses "
          f"gain {compare.COMPOSITE_GAIN:g} 1/s, the largest of these with no torque violation on this arm. "
          "Nor does it make every start safer: the `model_error` condition of [benchmark.md](benchmark.md) "
          "has runs where `blf_composite` reaches a barrier in the first second and `blf_lwnn` does not.",
          "",
          "## Per period",
          "",
          "Per arm: on the trajectory (f and f_u ratios, worst-joint rms e1, parameter change), then off it "
          "(the held-out set of `[metrics.learning]`, at the end of each period, and the excitation of "
          "each update's regressor over the period). Gains: the BLF law's largest lambda1 and its lambda2 "
          "(1/s), the oracle's kp (1/s^2) and kd (1/s), as the runs were built."]
    for name, data in results.items():
        L += _arm_section(name, data)
    L += ["", "## Reproduce", "", f"    {command}", "",
          "One arm with its own settings: `blf-mujoco run panda_model_error --set "
          "'controller.approximator.composite={gain=500.0, bandwidth=50.0}'`; the per-period keys are in "
          "`metrics.json` (docs/outputs.md). In `blf-mujoco compare` and `blf-mujoco benchmark` the option is "
          "the `blf_composite` preset (composite learning: `blf_composite_learning`).", ""]
    return "\n".join(L)


def main(docs: Path, periods: int, points: int = POINTS) -> Path:
    if periods < 3:
        raise SystemExit("--periods: at least 3 (the goal is stated for the third period)")
    path = docs / "composite.md"
    outputs.check_output_file(path, "--docs", "experiments.composite", "experiments")  # before any run
    figdir = docs / "figures" / "composite"
    figdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {}
    for name in ARMS:
        results[name] = run_arm(name, periods, points)
        _figure(name, results[name], figdir)
        print(f"{name}: done", flush=True)
    cmd = "python -m blf_mujoco.experiments.composite" + (f" --docs {docs}" if docs != Path("docs") else "") + \
        (f" --periods {periods}" if periods != 6 else "") + (f" --points {points}" if points != POINTS else "")
    gains = gain_study(periods)
    text = page(results, gains, periods, cmd, time.perf_counter() - t0, docs)
    return outputs.write_atomic(path, text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", type=Path, default=Path("docs"))
    ap.add_argument("--periods", type=int, default=6)
    ap.add_argument("--points", type=int, default=POINTS, help="[metrics.learning] points (held-out set)")
    a = ap.parse_args()
    print(main(a.docs, a.periods, a.points))
