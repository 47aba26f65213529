"""The neuron-count experiment: does the locally weighted NN need fewer neurons than a Gaussian RBF
network for the same accuracy on f (the paper's claim in sect. 1)?

    python -m blf_mujoco.experiments.neurons [--docs DIR] [--quick]

writes ``DIR/neurons.md`` (default ``docs``) and its figures in ``DIR/figures/neurons/``; every
number on the page comes from this run. Two arms: the one-link arm of sect. 4
(``paper_one_link_corrected``) and the planar two-link arm
(``two_link_sine``).

Part 1, capacity. The true f(X) = M^-1 (passive - bias) of the plant's exact model on the
constraint box D (X = [q, q'], uniform samples), each network on a full grid of p^(2n) centres
over the normalised box, fitted by (ridge-regularised) least squares: the best each architecture
can do with N neurons, free of learning-rate choices. The receptive-field radius (LWNN) and the
Gaussian width (RBF) are each picked per N from a few multiples of the grid spacing on a
validation set; the error is reported on a separate test set as nrmse_j = rms(f_j - f_hat_j) /
rms(f_j). Parameters per neuron differ: (2n + 1) n for the LWNN (a local linear model), n for
the RBF (one weight per output); both counts are reported.

Part 2, closed loop. The BLF law of the scenario with each network learning online from xi
(eqs. 29 and W' = Gamma S xi^T), on the same grids, with the scenario's gains, learning rate
(eta = Gamma) and projection bound (c_theta = c_w): tracking and f - f_hat after the settling
time. This depends on the learning rate as much as on the architecture.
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

from blf_mujoco import arms, outputs, plots, runner, scenario  # noqa: E402
from blf_mujoco.approximators.layouts import grid_centers  # noqa: E402
from blf_mujoco.plant import NominalModel  # noqa: E402
from blf_mujoco.scenario import SCENARIOS_DIR  # noqa: E402

SCENARIOS = ["paper_one_link_corrected", "two_link_sine"]

#: Grid points per input dimension tried in part 1, per arm (input dimension 2n).
CAPACITY_GRIDS = {
    "paper_one_link_corrected": {"lwnn": [2, 3, 4, 5, 6, 8, 10], "rbf": [2, 3, 4, 5, 6, 8, 10, 14]},
    "two_link_sine": {"lwnn": [2, 3, 4], "rbf": [2, 3, 4, 5, 6]},
}
#: Radius (LWNN) / width (RBF) candidates, as multiples of the grid spacing h = 2 / (p - 1).
LWNN_RADII = [0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0]
RBF_WIDTHS = [0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.5]
#: Relative ridge candidates: lambda = ridge * mean(diag(A^T A)), chosen on the validation set too.
RIDGES = [1e-12, 1e-9, 1e-6]
SAMPLES = {"train": 6000, "val": 2000, "test": 4000}
TARGETS = [0.05, 0.01, 0.001]  # nrmse levels for "neurons needed"

#: Grids of part 2 (closed loop), per arm.
LOOP_GRIDS = {
    "paper_one_link_corrected": {"lwnn": [2, 3, 4, 5], "rbf": [2, 3, 4, 5]},
    "two_link_sine": {"lwnn": [2, 3, 4], "rbf": [2, 3, 4]},
}
LOOP_RADIUS = 1.5  # mu = 1.5 h: the paper's ratio (mu = 1.5 on its spacing-1 grid)
LOOP_WIDTH = 1.0  # b = h

# --------------------------------------------------------------------------- features of the two nets
def lwnn_features(x: np.ndarray, centers: np.ndarray, mu: float) -> np.ndarray:
    """Regressors of the LWNN (22)-(24), (28): f_hat = F theta, F = [wbar_k, wbar_k (x - c_k)_i]_k,i,
    x normalised, shape (S, N (d + 1)). Rows outside every field are 0 (f_hat = 0 there)."""
    d2 = (x**2).sum(1)[:, None] + (centers**2).sum(1)[None, :] - 2.0 * x @ centers.T
    w = np.where(d2 < mu * mu, (1.0 - np.maximum(d2, 0.0) / (mu * mu)) ** 2, 0.0)  # (23)
    sw = w.sum(1, keepdims=True)
    wbar = np.divide(w, sw, out=np.zeros_like(w), where=sw > 0)  # (24)
    blocks = [wbar] + [wbar * (x[:, i:i + 1] - centers[None, :, i]) for i in range(x.shape[1])]  # (22)
    return np.concatenate(blocks, axis=1)


def rbf_features(x: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """S_k(x) = exp(-||x - c_k||^2 / b^2), shape (S, N)."""
    d2 = (x**2).sum(1)[:, None] + (centers**2).sum(1)[None, :] - 2.0 * x @ centers.T
    return np.exp(-np.maximum(d2, 0.0) / (width * width))


def fit(A: np.ndarray, y: np.ndarray, ridges=(1e-9,)) -> list[np.ndarray]:
    """Ridge least squares (A^T A + lambda I)^-1 A^T y, lambda = ridge * mean(diag(A^T A)), per ridge."""
    G = A.T @ A
    b = A.T @ y
    scale = max(float(np.mean(np.diag(G))), 1e-300)
    out = []
    for r in ridges:
        Gr = G.copy()
        Gr[np.diag_indices_from(Gr)] += r * scale
        out.append(np.linalg.solve(Gr, b))
    return out


def nrmse(f: np.ndarray, f_hat: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean((f - f_hat) ** 2, axis=0)) / np.sqrt(np.mean(f**2, axis=0))


# --------------------------------------------------------------------------------------- part 1
def _load(name: str):
    return scenario.resolve(scenario.load(SCENARIOS_DIR / f"{name}.toml"))


def sample_f(res, S: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(x, f): S uniform samples of D in normalised units and the plant's true f there (rad/s^2)."""
    exact = NominalModel(arms.compile_plant(res.build_spec(), res.tau_d, res.cfg.sim.timestep,
                                              res.cfg.sim.integrator))
    n = res.n
    x = rng.uniform(-1.0, 1.0, size=(S, 2 * n))
    offset = np.concatenate([res.q_center, np.zeros(n)])
    scale = np.concatenate([res.b1, res.b2])
    X = offset + x * scale
    f = np.empty((S, n))
    b, p = np.zeros(n), np.zeros(n)
    for r in range(S):
        M = exact.dynamics(X[r, :n], X[r, n:], b, p)
        f[r] = np.linalg.solve(M, p - b)
    return x, f


def capacity(name: str, quick: bool, rng: np.random.Generator) -> dict:
    res = _load(name)
    n, d = res.n, 2 * res.n
    k = 0.25 if quick else 1.0
    sets = {s: sample_f(res, int(m * k), rng) for s, m in SAMPLES.items()}
    out = {"name": name, "n": n, "rows": [], "rms_f": list(np.sqrt(np.mean(sets["test"][1] ** 2, axis=0)))}
    grids = CAPACITY_GRIDS[name]
    for net in ("lwnn", "rbf"):
        for p in grids[net][: 3 if quick else None]:
            c = grid_centers(d, p)
            h = 2.0 / (p - 1)
            best = None
            for ratio in (LWNN_RADII if net == "lwnn" else RBF_WIDTHS):
                feats = ((lambda x, c=c, w=ratio * h: lwnn_features(x, c, w)) if net == "lwnn"
                         else (lambda x, c=c, w=ratio * h: rbf_features(x, c, w)))
                Fv = feats(sets["val"][0])
                for ridge, theta in zip(RIDGES, fit(feats(sets["train"][0]), sets["train"][1], RIDGES)):
                    val = float(np.max(nrmse(sets["val"][1], Fv @ theta)))
                    if best is None or val < best[0]:
                        test = nrmse(sets["test"][1], feats(sets["test"][0]) @ theta)
                        best = (val, ratio, test, ridge)
            N = len(c)
            out["rows"].append({"net": net, "p": p, "neurons": N,
                                "params": N * (d + 1) * n if net == "lwnn" else N * n,
                                "ratio": best[1], "nrmse": [float(v) for v in best[2]], "ridge": best[3]})
    return out


def needed(rows, net, target, key="neurons"):
    """Smallest count of ``net`` whose max-over-outputs nrmse <= target; None if none tested."""
    ok = [r[key] for r in rows if r["net"] == net and max(r["nrmse"]) <= target]
    return min(ok) if ok else None


# --------------------------------------------------------------------------------------- part 2
def closed_loop(name: str, quick: bool) -> dict:
    res0 = _load(name)
    base, n = res0.scenario, res0.n
    own = base.controller.model_dump(mode="python")["approximator"]
    eta, cb = float(own["eta"]), float(own["c_theta"])
    entries = [("none", 0, {"kind": "none"})]
    if name == "paper_one_link_corrected":
        entries.append(("lwnn paper13", 13, dict(own)))
    grids = LOOP_GRIDS[name]
    for net in ("lwnn", "rbf"):
        for p in grids[net][: 2 if quick else None]:
            h = 2.0 / (p - 1)
            if net == "lwnn":
                a = {"kind": "lwnn", "layout": "grid", "grid_points": p, "mu": LOOP_RADIUS * h, "eta": eta,
                     "c_theta": cb}
            else:
                a = {"kind": "rbf", "grid_points": p, "width": LOOP_WIDTH * h, "gamma": eta, "c_w": cb}
            entries.append((f"{net} {p}^{2 * n}", p ** (2 * n), a))
    rows = []
    for label, N, a in entries:
        table = base.to_dict()
        table["controller"]["approximator"] = a
        if quick:
            table["sim"]["t_end"] = min(table["sim"]["t_end"], 4.0)
        scn = scenario.from_dict(table, f"{base.source} [{label}]")
        r = runner.simulate(runner.build(scenario.resolve(scn)))
        m = r.metrics
        rows.append({"label": label, "net": a["kind"], "neurons": N, "status": m["status"],
                     "rms_e1_settled": m["rms_e1_settled"], "rms_f_tilde_settled": m["rms_f_tilde_settled"],
                     "rms_f_tilde_eff_settled": m["rms_f_tilde_eff_settled"], "rms_f_settled": m["rms_f_settled"],
                     "max_abs_tau": m["max_abs_tau"], "violations_tau": m["violations"]["tau"],
                     "wall_time_s": m["wall_time_s"], "engine": m.get("engine", "")})
    cfg = base.cfg
    t_end = min(cfg.sim.t_end, 4.0) if quick else cfg.sim.t_end
    return {"name": name, "rows": rows, "eta": eta, "c": cb, "t_end": t_end, "settle": cfg.metrics.settle_time,
            "dt": cfg.sim.timestep}


# --------------------------------------------------------------------------------------- the page
def _plot(cap: list[dict], loop: list[dict], figdir: Path) -> list[Path]:
    figdir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(2, len(cap), figsize=(5.2 * len(cap), 7.2), squeeze=False)
    for j, c in enumerate(cap):
        for r, key in enumerate(("neurons", "params")):
            ax = axes[r, j]
            for net, style in (("lwnn", "o-"), ("rbf", "s--")):
                rows = [x for x in c["rows"] if x["net"] == net]
                ax.loglog([x[key] for x in rows], [max(x["nrmse"]) for x in rows], style,
                          label="locally weighted NN" if net == "lwnn" else "Gaussian RBF")
            for t in TARGETS:
                ax.axhline(t, color="grey", ls=":", lw=0.8)
            ax.set_xlabel("neurons" if key == "neurons" else "parameters")
            ax.set_ylabel("test nrmse of f (max over outputs)")
            ax.set_title(f"{c['name']}: best fit vs {key}", fontsize=9)
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
    fig.tight_layout()
    p = figdir / "capacity.png"
    plots.save(fig, p)
    paths.append(p)
    fig, axes = plt.subplots(1, len(loop), figsize=(5.2 * len(loop), 3.8), squeeze=False)
    for j, lp in enumerate(loop):
        ax = axes[0, j]
        for net, style in (("lwnn", "o-"), ("rbf", "s--")):
            rows = [x for x in lp["rows"] if x["net"] == net and x["label"] != "lwnn paper13"]
            ax.semilogy([x["neurons"] for x in rows], [max(x["rms_e1_settled"]) for x in rows], style,
                        label="BLF + locally weighted NN" if net == "lwnn" else "BLF + Gaussian RBF")
        none = [x for x in lp["rows"] if x["net"] == "none"][0]
        ax.axhline(max(none["rms_e1_settled"]), color="k", ls=":", lw=1.0, label="BLF, f_hat = 0")
        ax.set_xscale("log")
        ax.set_xlabel("neurons")
        ax.set_ylabel("rms e1 after settle_time (rad, max over joints)")
        ax.set_title(f"{lp['name']}: closed loop", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    p = figdir / "closed_loop.png"
    plots.save(fig, p)
    paths.append(p)
    return paths


def _g(v) -> str:
    return f"{v:.3g}"


def page(cap, loop, figs, wall, quick) -> str:
    L = [
        "# Neurons: locally weighted NN against a Gaussian RBF network",
        "",
        "Generated by `python -m blf_mujoco.experiments.neurons` (source: `blf_mujoco/experiments/neurons.py`);",
        "do not edit by hand." + (" **Quick run (--quick): reduced sizes, not the reference numbers.**" if quick else ""),
        f"Last run: {datetime.date.today().isoformat()}, MuJoCo {mujoco.__version__}, Python "
        f"{platform.python_version()}, {wall:.0f} s wall time.",
        "",
        "The paper (sect. 1): \"In locally weighted NNs, estimators composed of independently adjusted local",
        "models are used to reach the desired approximation accuracy. Thus, fewer neurons are needed to",
        "approximate smooth functions in the desired accuracy compared with other NNs.\" Tested here against",
        "the standard network of BLF-NN manipulator designs, a Gaussian RBF network (He, Chen & Yin 2016),",
        "on the one-link arm of sect. 4 (`paper_one_link_corrected`, f(q, q') on",
        "[-1, 1] x [-1, 1]) and the planar two-link arm (`two_link_sine`, 4 inputs).",
        "",
        "## 1. Capacity: the best fit with N neurons",
        "",
        "f = M^-1 (passive - bias) of the plant's exact model, sampled uniformly on the constraint box D",
        f"({SAMPLES['train']} training, {SAMPLES['val']} validation, {SAMPLES['test']} test points"
        + (", a quarter of that in this quick run" if quick else "") + "). Each network has a full grid of",
        "p^(2n) centres on the normalised box and is fitted by ridge least squares, i.e. the best parameters,",
        "with no learning rate involved. Radius mu (LWNN) and width b (RBF, S = exp(-||x - c||^2 / b^2)) are",
        f"chosen per N on the validation set among {LWNN_RADII} and {RBF_WIDTHS} times the grid spacing",
        f"h = 2/(p - 1), the relative ridge among {RIDGES}. Error: nrmse_j = rms(f_j - f_hat_j)/rms(f_j) on",
        "the test set. A neuron of the",
        "LWNN carries (2n + 1) n parameters (a local linear model per output), one of the RBF n (a weight per",
        "output).",
        "",
    ]
    for c in cap:
        n = c["n"]
        L += [f"### `{c['name']}` ({n} joint{'s' if n > 1 else ''}, 2n = {2 * n} inputs; rms f = "
              + ", ".join(_g(v) for v in c["rms_f"]) + " rad/s^2)", "",
              "| network | grid | neurons | parameters | radius or width / h | ridge | test nrmse per output |",
              "|---|---|---|---|---|---|---|"]
        for r in c["rows"]:
            L.append(f"| {'LWNN' if r['net'] == 'lwnn' else 'RBF'} | {r['p']}^{2 * n} | {r['neurons']} | "
                     f"{r['params']} | {r['ratio']:g} | {r['ridge']:g} | " + ", ".join(f"{v:.2e}" for v in r["nrmse"]) + " |")
        L += ["", "| accuracy (max over outputs) | LWNN neurons | RBF neurons | LWNN parameters | RBF parameters |",
              "|---|---|---|---|---|"]
        for t in TARGETS:
            def cell(net, key, t=t, c=c):
                v = needed(c["rows"], net, t, key)
                top = max(x[key] for x in c["rows"] if x["net"] == net)
                return str(v) if v is not None else f"> {top} (not reached)"
            L.append(f"| nrmse <= {t:g} | {cell('lwnn', 'neurons')} | {cell('rbf', 'neurons')} | "
                     f"{cell('lwnn', 'params')} | {cell('rbf', 'params')} |")
        L.append("")
    L += [f"![capacity](figures/neurons/{figs[0].name})", "",
          "## 2. Closed loop: the BLF law learning online", "",
          "The scenario's BLF gains, the same grids, the scenario's learning rate and projection bound for",
          f"both networks (eta = Gamma, c_theta = c_w), mu = {LOOP_RADIUS:g} h (the paper's ratio) and b = "
          f"{LOOP_WIDTH:g} h; the whole horizon of the scenario. What is learned online depends on the learning",
          "rate and on the excitation along one trajectory as much as on the architecture, and e3 carries part",
          "of f ([O2](errata.md#o2)): rms(f - f_hat + M^-1 e3) is the part of f that neither carries.", ""]
    for lp in loop:
        L += [f"### `{lp['name']}` (eta = Gamma = {lp['eta']:g}, c_theta = c_w = {lp['c']:g}, horizon {lp['t_end']:g} s, "
              f"settled: t > {lp['settle']:g} s, physics step {lp['dt']:g} s)", "",
              "| network | neurons | status | rms e1 settled (rad) | rms f - f_hat settled (rad/s^2) | "
              "rms f - f_hat + M^-1 e3 settled | max abs tau (N m) | steps over tau_d | wall (s), engine |",
              "|---|---|---|---|---|---|---|---|---|"]
        for r in lp["rows"]:
            L.append(f"| {r['label']} | {r['neurons']} | {r['status']} | "
                     + ", ".join(f"{v:.2e}" for v in r["rms_e1_settled"]) + " | "
                     + ", ".join(_g(v) for v in r["rms_f_tilde_settled"]) + " | "
                     + ", ".join(_g(v) for v in r["rms_f_tilde_eff_settled"]) + " | "
                     + ", ".join(_g(v) for v in r["max_abs_tau"]) + " | "
                     + ", ".join(str(v) for v in r["violations_tau"]) + f" | {r['wall_time_s']:.1f}, {r['engine']} |")
        L.append("")
    L += [f"![closed loop](figures/neurons/{figs[1].name})", "", "## Reading", ""]
    L += _reading(cap, loop)
    return "\n".join(L) + "\n"


def _reading(cap, loop) -> list[str]:
    out = []

    def count(v):
        return str(v) if v is not None else "more than tried"

    for c in cap:
        for t in TARGETS:
            a, b = needed(c["rows"], "lwnn", t), needed(c["rows"], "rbf", t)
            pa, pb = needed(c["rows"], "lwnn", t, "params"), needed(c["rows"], "rbf", t, "params")
            if a is None and b is None:
                out.append(f"- `{c['name']}`, nrmse <= {t:g}: neither network reached it on the grids tried.")
                continue
            if b is None or (a is not None and a < b):
                who = "fewer neurons for the LWNN, as claimed"
            elif a is None or b < a:
                who = "fewer neurons for the RBF: the claim does not hold here"
            else:
                who = "the same number of neurons"
            if pb is None or (pa is not None and pa < pb):
                par = "fewer parameters for the LWNN too"
            elif pa is None or pb < pa:
                par = "but fewer parameters for the RBF"
            else:
                par = "the same number of parameters"
            out.append(f"- `{c['name']}`, nrmse <= {t:g}: LWNN {count(a)} neurons ({count(pa)} parameters), "
                       f"RBF {count(b)} neurons ({count(pb)} parameters): {who}; {par}.")
    for lp in loop:
        best = {net: min((r for r in lp["rows"] if r["net"] == net and r["label"] != "lwnn paper13"),
                         key=lambda r: max(r["rms_e1_settled"])) for net in ("lwnn", "rbf")}
        none = [r for r in lp["rows"] if r["net"] == "none"][0]
        over = [r["label"] for r in lp["rows"] if sum(r["violations_tau"])]
        out.append(f"- `{lp['name']}`, closed loop: best settled rms e1 (max over joints) "
                   f"{max(best['lwnn']['rms_e1_settled']):.2e} rad with the LWNN ({best['lwnn']['neurons']} neurons), "
                   f"{max(best['rbf']['rms_e1_settled']):.2e} with the RBF ({best['rbf']['neurons']}), "
                   f"{max(none['rms_e1_settled']):.2e} with f_hat = 0; commanded torque above tau_d: "
                   + (", ".join(over) if over else "none") + ".")
    out.append("- A neuron is not a parameter: an LWNN neuron holds (2n + 1) n numbers, an RBF neuron n. The claim")
    out.append("  counts neurons; at equal parameter counts the comparison above is the one to read.")
    return out


def main(docs: Path, quick: bool = False) -> Path:
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    cap = [capacity(name, quick, rng) for name in SCENARIOS]
    loop = [closed_loop(name, quick) for name in SCENARIOS]
    figs = _plot(cap, loop, Path(docs) / "figures" / "neurons")
    out = Path(docs) / "neurons.md"
    outputs.check_output_file(out, "--docs", "experiments.neurons", "experiments")
    return outputs.write_atomic(out, page(cap, loop, figs, time.perf_counter() - t0, quick))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--docs", default="docs", help="docs folder (default docs)")
    ap.add_argument("--quick", action="store_true", help="reduced sizes (for a smoke test)")
    a = ap.parse_args()
    print(f"wrote {main(Path(a.docs), a.quick)}")
