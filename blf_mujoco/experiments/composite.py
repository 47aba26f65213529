"""Does the network learn f? The paper's update (29) against Slotine-Li composite adaptation and
Pan-Yu composite learning (docs/composite.md), per period of the reference, on every shipped arm
with a periodic reference.

    python -m blf_mujoco.experiments.composite [--docs DIR] [--periods P]

writes ``DIR/composite.md`` (default ``docs``) and its figures in ``DIR/figures/composite/``; every
number on the page comes from this run. Per arm, four controllers built as ``blf-mujoco compare``
builds them: ``blf_lwnn`` (the scenario's BLF gains and LWNN, the paper's update), ``blf_composite``
(the same plus the instantaneous prediction-error term of composite adaptation, (C4)),
``blf_composite_learning`` (the same plus Pan-Yu's interval-excitation term, (P5); Python engine)
and ``ctc_oracle`` (computed torque with the plant's exact
model: the tracking an exact model gives, an upper bound only). Each runs ``P`` periods (default 6).
"""

from __future__ import annotations

import argparse
import datetime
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
LABEL = {"blf_lwnn": "paper (29)", "blf_composite": "composite adaptation (C4)",
         "blf_composite_learning": "composite learning (P5)", "ctc_oracle": "ctc_oracle (ORACLE)"}
TARGET_RATIO = 0.1  # the goal: rms(f - f_hat) / rms(f) <= 0.1 by the third period
TARGET_TRACKING = 3.0  # and rms e1 within 3x of the oracle


def _period(name: str) -> float:
    return runner.build(scenario.resolve(scenario.load(name))).reference.period()


def run_arm(name: str, periods: int) -> dict:
    P = _period(name)
    scn = scenario.load(name, [f"sim.t_end={periods * P!r}", f"metrics.settle_time={2 * P!r}"])
    out = {"period": P, "runs": {}}
    for e in compare.entries(scn, CONTROLLERS):
        t0 = time.perf_counter()
        _, r = runner.run_scenario(e.scn, None)
        m = r.metrics
        m["_wall"] = time.perf_counter() - t0
        m["_composite"] = e.res.controller.model_dump().get("approximator", {}).get("composite")
        out["runs"][e.name] = m
    return out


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
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for c, style, color in (("blf_lwnn", "o-", "C0"), ("blf_composite", "s-", "C1"),
                            ("blf_composite_learning", "^-", "C2")):
        m = runs[c]
        p = np.arange(1, len(m["rms_e1_by_period"]) + 1)
        ax[0].semilogy(p, m["f_tilde_ratio_by_period"], style, color=color, label=f"{LABEL[c]}: f")
        ax[0].semilogy(p, m["f_u_tilde_ratio_by_period"], style[0] + "--", color=color, mfc="none",
                       label=f"{LABEL[c]}: f_u")
        ax[1].semilogy(p, _e1(m), style, color=color, label=LABEL[c])
        ax[2].semilogy(p, m["param_change_by_period"], style, color=color, label=LABEL[c])
    o = runs["ctc_oracle"]
    ax[1].semilogy(np.arange(1, len(o["rms_e1_by_period"]) + 1), _e1(o), "k:", label=LABEL["ctc_oracle"])
    ax[0].axhline(TARGET_RATIO, color="grey", lw=0.8)
    ax[0].set_title("rms(f - f_hat) / rms(f), joints pooled")
    ax[1].set_title("rms e1 per period, worst joint (rad)")
    ax[2].set_title("||theta(end) - theta(start)|| / ||theta(end)||")
    for a in ax:
        a.set_xlabel("period")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(name)
    fig.tight_layout()
    path = figdir / f"{name}.png"
    plots.save(fig, path)
    return path


def page(results: dict, gains: list[dict], periods: int, command: str, wall: float, docs: Path) -> str:
    gain, bw = compare.COMPOSITE_GAIN, compare.COMPOSITE_BANDWIDTH
    L = ["# Does the network learn f? Composite adaptation and composite learning against the paper's update",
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
         f"forgetting {presets.CL_FORGETTING:g} 1/s; it runs in the Python engine only.",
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
         "composite adaptation and learning (and, through xi, the paper's update) makes f_hat converge to. Without model error "
         "f_u = f. With the 20 % model error of `panda_model_error` (plant 1.2 x heavier), f_u is about 1.2 f "
         "(the gravity torque is 1.2 x what M_n^-1 expects), so even a perfect f_hat = f_u leaves "
         "rms(f - f_hat) / rms(f) near 0.2: the goal \"<= 0.1 against f\" cannot be met by any learner "
         "that uses the nominal model, and the page reports both ratios. The metrics are "
         "`f_tilde_ratio_by_period` (against f) and `f_u_tilde_ratio_by_period` (against f_u), joints pooled; "
         "`rms_f_u_tilde_settled` per joint; the recorded columns `qdd` (the plant's q'' without the "
         "disturbance) and `minv_tau` (M_n^-1 tau_a) give f_u = qdd - minv_tau (docs/outputs.md).",
         "",
         f"## Headline: the third period, per arm ({periods} periods run)",
         "",
         "Ratios are rms(f - f_hat) / rms(f) and rms(f_u - f_hat) / rms(f_u), all joints pooled; tracking is "
         "the worst joint's rms e1 in that period; \"x oracle\" divides it by the oracle's.",
         "",
         "| arm | update | f ratio | f_u ratio | rms e1 (rad) | x oracle | param change | status |",
         "|---|---|---|---|---|---|---|---|"]
    for name, data in results.items():
        o = _e1(data["runs"]["ctc_oracle"])
        for c in LEARNERS:
            m = data["runs"][c]
            p = 2 if len(m["rms_e1_by_period"]) > 2 else len(m["rms_e1_by_period"]) - 1
            e1 = _e1(m)[p]
            L.append(f"| `{name}` | {LABEL[c]} | {_fmt(m['f_tilde_ratio_by_period'][p])} | "
                     f"{_fmt(m['f_u_tilde_ratio_by_period'][p])} | {_fmt(e1)} | {_fmt(e1 / o[p], 2)} | "
                     f"{_fmt(m['param_change_by_period'][p], 2)} | {m['status']} |")
    # What was reached, stated from the numbers.
    met_f = [n for n, d in results.items() if d["runs"]["blf_composite"]["f_tilde_ratio_by_period"][2] <= TARGET_RATIO]
    met_fu = [n for n, d in results.items()
              if d["runs"]["blf_composite"]["f_u_tilde_ratio_by_period"][2] <= TARGET_RATIO]
    lower = [n for n, d in results.items()
             if d["runs"]["blf_composite"]["f_u_tilde_ratio_by_period"][2] < d["runs"]["blf_lwnn"]["f_u_tilde_ratio_by_period"][2]]
    track = [n for n, d in results.items()
             if _e1(d["runs"]["blf_composite"])[2] <= TARGET_TRACKING * _e1(d["runs"]["ctc_oracle"])[2]]
    better = [n for n, d in results.items() if _e1(d["runs"]["blf_composite"])[2] < _e1(d["runs"]["blf_lwnn"])[2]]
    n = len(results)
    L += ["",
          "Against the goal (third period, composite adaptation):",
          "",
          f"- rms(f_u - f_hat) / rms(f_u) <= {TARGET_RATIO:g}: {len(met_fu)} of {n} arms ({', '.join(met_fu) or 'none'});",
          f"- rms(f - f_hat) / rms(f) <= {TARGET_RATIO:g}: {len(met_f)} of {n} ({', '.join(met_f) or 'none'});",
          f"- lower f_u ratio than the paper's update: {len(lower)} of {n} ({', '.join(lower) or 'none'});",
          f"- tracking within {TARGET_TRACKING:g}x of the oracle: {len(track)} of {n} ({', '.join(track) or 'none'}); "
          f"better tracking than the paper's update: {len(better)} of {n} ({', '.join(better) or 'none'}).",
          "",
          "Why tracking stays far from the oracle although f_hat is learned: the oracle cancels f exactly with "
          "kp = 25, kd = 10, while the BLF law keeps its soft gains (lambda1 = 2, lambda2 = 5 1/s on the 7-DOF "
          "arms) and a residual f_u - f_hat of a few tenths of a rad/s^2 on the worst joint still drives e1 "
          "through them; the pooled ratio hides that the error is largest, relatively, on the joints where f "
          "is small (per-joint `rms_f_u_tilde_settled` in the metrics). A local linear model per field also "
          "cannot fit f exactly over the region a field covers, so the parameters keep moving with the "
          "state: the parameter change per period does not go to 0 with either update.",
          "",
          "## Cost per step",
          "",
          "Wall time per control step of this page's runs (their `wall_time_s` / `steps`; the engine each "
          "ran in: composite learning runs in the Python engine only; `python bench/update_law.py` times "
          "them all in the Python engine, side by side):",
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
          "## Per period"]
    for name, data in results.items():
        runs = data["runs"]
        comp = runs["blf_composite"]["_composite"]
        cl = runs["blf_composite_learning"]
        L += ["", f"### `{name}` (period {data['period']:.4g} s; composite gain {comp['gain']:g} 1/s, "
                  f"bandwidth {comp['bandwidth']:g} rad/s)", "",
              f"![{name}: per period](figures/composite/{name}.png)", "",
              f"Composite learning at the end: {cl.get('ie_fields_excited', 0)} of {cl.get('ie_fields_stored', 0)} "
              f"fields interval-excited (sigma_min(Q_k) >= {_fmt(cl.get('ie_level'))}; largest "
              f"{_fmt(cl.get('ie_sigma_min_max'))}, median {_fmt(cl.get('ie_sigma_min_median'))}).", "",
              "| period | f ratio, paper | f ratio, adaptation | f ratio, learning | f_u ratio, paper | "
              "f_u ratio, adaptation | f_u ratio, learning | rms e1 paper | rms e1 adaptation | rms e1 learning | "
              "rms e1 oracle | param change paper | param change adaptation | param change learning |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        a, b, c, o = runs["blf_lwnn"], runs["blf_composite"], cl, runs["ctc_oracle"]
        for p in range(len(a["rms_e1_by_period"])):
            L.append("| " + " | ".join([str(p + 1)] + [_fmt(m[k][p]) for k in ("f_tilde_ratio_by_period",
                                                                              "f_u_tilde_ratio_by_period")
                                                       for m in (a, b, c)]
                                       + [_fmt(_e1(m)[p]) for m in (a, b, c, o)]
                                       + [_fmt(m["param_change_by_period"][p], 2) for m in (a, b, c)]) + " |")
    L += ["", "## Reproduce", "", f"    {command}", "",
          "One arm with its own settings: `blf-mujoco run panda_model_error --set "
          "'controller.approximator.composite={gain=500.0, bandwidth=50.0}'`; the per-period keys are in "
          "`metrics.json` (docs/outputs.md). In `blf-mujoco compare` and `blf-mujoco benchmark` the option is "
          "the `blf_composite` preset (composite learning: `blf_composite_learning`).", ""]
    return "\n".join(L)


def main(docs: Path, periods: int) -> Path:
    if periods < 3:
        raise SystemExit("--periods: at least 3 (the goal is stated for the third period)")
    figdir = docs / "figures" / "composite"
    figdir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {}
    for name in ARMS:
        results[name] = run_arm(name, periods)
        _figure(name, results[name], figdir)
        print(f"{name}: done", flush=True)
    cmd = "python -m blf_mujoco.experiments.composite" + (f" --docs {docs}" if docs != Path("docs") else "") + \
        (f" --periods {periods}" if periods != 6 else "")
    gains = gain_study(periods)
    text = page(results, gains, periods, cmd, time.perf_counter() - t0, docs)
    path = docs / "composite.md"
    outputs.check_output_file(path, "--docs", "experiments.composite", "experiments")
    return outputs.write_atomic(path, text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", type=Path, default=Path("docs"))
    ap.add_argument("--periods", type=int, default=6)
    a = ap.parse_args()
    print(main(a.docs, a.periods))
