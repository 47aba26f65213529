"""The three panels of the paper's Fig. 1, drawn with matplotlib (Agg, headless).

    fig1a_errors.png   e1, e2, e3 with their barriers +-k1, +-k2, +-k3
    fig1b_states.png   q, q', tau with the constraints b1, b2, tau_d (and y_d on q)
    fig1c_f_tilde.png  f - f_hat, and f - (f_hat - M^-1 e3) (what e2' actually sees)

One column per joint (at most 7).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_MAX_COLS = 7


def _panel(rows, t, n, title, path: Path, width_per_col=3.6, height_per_row=2.0):
    cols = min(n, _MAX_COLS)
    fig, axes = plt.subplots(len(rows), cols, figsize=(max(6.0, width_per_col * cols),
                                                      height_per_row * len(rows) + 0.6),
                             sharex=True, squeeze=False)
    for r, (label, curves, bound) in enumerate(rows):
        for j in range(cols):
            ax = axes[r, j]
            for y, style, name in curves:
                if y is not None:
                    ax.plot(t, y[:, j], style, lw=1.0, label=name)
            if bound is not None:
                b, c = bound
                c = 0.0 if c is None else c[j]
                ax.axhline(c + b[j], color="r", ls="--", lw=0.8)
                ax.axhline(c - b[j], color="r", ls="--", lw=0.8, label="bound")
            if j == 0:
                ax.set_ylabel(label)
            if r == 0 and n > 1:
                ax.set_title(f"joint {j + 1}", fontsize=9)
            if r == len(rows) - 1:
                ax.set_xlabel("t (s)")
            ax.grid(alpha=0.3)
        if any(name for _, _, name in curves) or bound is not None:
            axes[r, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig1(series: dict[str, np.ndarray], res, out_dir: Path) -> list[Path]:
    """Write the three panels for one run into ``out_dir``; returns their paths."""
    t, n = series["t"], res.n
    name = res.cfg.scenario.name
    ctrl = res.controller
    k = {key: getattr(ctrl, key, None) for key in ("k1", "k2", "k3")}
    written = []
    e1 = series.get("e1", series["q"] - series["yd"])
    rows = [("e1 (rad)", [(e1, "b-", "")], (k["k1"], None) if k["k1"] is not None else None)]
    if "e2" in series:
        rows.append(("e2 (rad/s)", [(series["e2"], "b-", "")], (k["k2"], None)))
    if "e3" in series:
        rows.append(("e3 (N m)", [(series["e3"], "b-", "")], (k["k3"], None)))
    written.append(_panel(rows, t, n, f"{name}: (a) tracking errors and barriers",
                          out_dir / "fig1a_errors.png"))
    rows = [
        ("q (rad)", [(series["q"], "b-", "q"), (series["yd"], "k:", "y_d")], (res.b1, res.q_center)),
        ("q' (rad/s)", [(series["qd"], "b-", "")], (res.b2, None)),
        ("tau (N m)", [(series["tau_cmd"], "b-", "commanded")], (res.tau_d, None)),
    ]
    written.append(_panel(rows, t, n, f"{name}: (b) states and torque with constraints",
                          out_dir / "fig1b_states.png"))
    if "f_hat" in series:
        ft = series["f"] - series["f_hat"]
        curves = [(ft, "b-", "f - f_hat")]
        if "minv_e3" in series:
            curves.append((ft + series["minv_e3"], "g-", "f - (f_hat - M^-1 e3)"))
        written.append(_panel([("(rad/s^2)", curves, None)], t, n,
                              f"{name}: (c) NN approximation error", out_dir / "fig1c_f_tilde.png",
                              height_per_row=2.6))
    return written
