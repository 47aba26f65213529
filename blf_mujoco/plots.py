"""The paper's Fig. 1 panels and the overlays of `compare`, drawn with matplotlib (Agg, headless).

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


def save(fig, path: Path, dpi: int = 110) -> Path:
    """Write a figure whole (:func:`blf_mujoco.outputs.atomic_path`) and close it: the one way this
    tool saves a figure."""
    from blf_mujoco.outputs import atomic_path

    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def _decorate(ax, bound, j: int, r: int, rows: int, n: int, label: str, names: list[str] | None = None) -> None:
    """Bounds +-b around c (``bound`` = (b, c or None)), labels, title and grid of panel (r, j);
    the column's title is the arm's joint name (``names``, the model's), else "joint j+1"."""
    if bound is not None:
        b, c = bound
        c = 0.0 if c is None else c[j]
        ax.axhline(c + b[j], color="r", ls="--", lw=0.8)
        ax.axhline(c - b[j], color="r", ls="--", lw=0.8, label="bound")
    if j == 0:
        ax.set_ylabel(label)
    if r == 0 and n > 1:
        ax.set_title(names[j] if names is not None and j < len(names) else f"joint {j + 1}", fontsize=9)
    if r == rows - 1:
        ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)


def _panel(rows, t, n, title, path: Path, width_per_col=3.6, height_per_row=2.0, names: list[str] | None = None):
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
            _decorate(ax, bound, j, r, len(rows), n, label, names)
        if any(name for _, _, name in curves) or bound is not None:
            axes[r, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save(fig, path)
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
                          out_dir / "fig1a_errors.png", names=res.joint_names))
    rows = [
        ("q (rad)", [(series["q"], "b-", "q"), (series["yd"], "k:", "y_d")], (res.b1, res.q_center)),
        ("q' (rad/s)", [(series["qd"], "b-", "")], (res.b2, None)),
        ("tau (N m)", [(series["tau_cmd"], "b-", "commanded")], (res.tau_d, None)),
    ]
    written.append(_panel(rows, t, n, f"{name}: (b) states and torque with constraints",
                          out_dir / "fig1b_states.png", names=res.joint_names))
    if "f_hat" in series:
        ft = series["f"] - series["f_hat"]
        curves = [(ft, "b-", "f - f_hat")]
        if "minv_e3" in series:
            curves.append((ft + series["minv_e3"], "g-", "f - (f_hat - M^-1 e3)"))
        written.append(_panel([("(rad/s^2)", curves, None)], t, n,
                              f"{name}: (c) NN approximation error", out_dir / "fig1c_f_tilde.png",
                              height_per_row=2.6, names=res.joint_names))
    return written


def overlay(runs: dict[str, dict[str, np.ndarray]], res, out_dir: Path, oracle: set[str] = frozenset(),
            k1: np.ndarray | None = None) -> list[Path]:
    """Overlay plots of several runs of one scenario (``blf-mujoco compare``), one column per joint:

        compare_e1.png      e1 = q - y_d (with +-k1 when every BLF entry has the same k1), and abs(e1), log scale
        compare_tau.png     commanded tau with +-tau_d
        compare_states.png  q with y_d and the box q_center +- b1; q' with +-b2

    Runs may have different lengths (a breached run stops early). Oracle entries are dashed.
    """
    n = res.n
    cols = min(n, _MAX_COLS)
    name = res.cfg.scenario.name
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    style = {r: (colors[i % len(colors)], "--" if r in oracle else "-") for i, r in enumerate(runs)}

    def fig(rows, title, path):
        f, axes = plt.subplots(len(rows), cols, figsize=(max(6.0, 3.8 * cols), 2.3 * len(rows) + 0.8),
                               sharex=True, squeeze=False)
        for r, (label, key, bound, center) in enumerate(rows):
            for j in range(cols):
                ax = axes[r, j]
                for run, s in runs.items():
                    y = s["q"] - s["yd"] if key in ("e1", "abs_e1") else s[key]
                    if key == "abs_e1":
                        y = np.maximum(np.abs(y), 1e-12)
                    c, ls = style[run]
                    ax.plot(s["t"], y[:, j], color=c, ls=ls, lw=1.0,
                            label=run + (" (oracle)" if run in oracle else ""))
                if key == "q":
                    s0 = max(runs.values(), key=lambda s: len(s["t"]))
                    ax.plot(s0["t"], s0["yd"][:, j], "k:", lw=1.0, label="y_d")
                if key == "abs_e1":
                    ax.set_yscale("log")
                _decorate(ax, None if bound is None else (bound, center), j, r, len(rows), n, label,
                          res.joint_names)
        axes[0, 0].legend(fontsize=7, loc="upper right")
        f.suptitle(f"{name}: {title}", fontsize=10)
        f.tight_layout()
        save(f, path)
        return path

    return [
        fig([("e1 (rad)", "e1", k1, None), ("abs(e1) (rad)", "abs_e1", None, None)],
            "tracking error e1 = q - y_d", out_dir / "compare_e1.png"),
        fig([("tau (N m)", "tau_cmd", res.tau_d, None)], "commanded torque", out_dir / "compare_tau.png"),
        fig([("q (rad)", "q", res.b1, res.q_center), ("q' (rad/s)", "qd", res.b2, None)],
            "states and constraints", out_dir / "compare_states.png"),
    ]
