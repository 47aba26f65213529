"""The figures: failure rates with their intervals and the smallest margins over seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from blf_mujoco.benchmark.suite import BenchmarkCfg
from blf_mujoco.benchmark.tables import _num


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
