"""The hints of ``blf-mujoco check``: which condition is tight and what to change, one line per finding,
the most binding first (docs/feasibility.md#hints).

- the torque the reference needs with the nominal model, tau_ref = M(y_d) y_d'' + bias - passive,
  against tau_d (no law follows y_d beyond it; above :data:`TIGHT_SHARE` of it little is left for the
  feedback: the barrier on e3 and the learning);
- the lower bound of eps against the projection box: the c_theta (LWNN) or c_w (RBF) that would let
  f_hat reach sup abs(f) over D;
- the sampled-data gain over the sub-level set: which loop, where, and what shrinks it;
- omega dt along y_d at e = 0 (the rule init uses).
"""

from __future__ import annotations

import math

import numpy as np

from blf_mujoco.feasibility.bounds import OMEGA_DT_WARN

#: The share of tau_d above which the torque the reference needs is called tight: the heavier-link
#: arm of tests/test_feasibility.py breaks down at 1.5 s with 119 % of tau_d and runs at 74 %.
TIGHT_SHARE = 0.8


def hints(r, res, g, approx_table: dict) -> list[str]:
    """The hint lines for report ``r`` of resolved scenario ``res`` (gains ``g``)."""
    names, tau_d = res.joint_names, res.tau_d
    over, tight, rest = [], [], []
    for i, j in enumerate(names):
        need, t = r.tau_ref[i], r.tau_ref_t[i]
        if need > tau_d[i]:
            over.append(f"{j}: the reference needs abs(tau) up to {need:.4g} N m with the nominal model (at t = {t:.3g} s), "
                        f"above tau_d = {tau_d[i]:.4g}: no law follows y_d there; raise tau_d above {need:.4g} or "
                        f"shrink or slow the reference (amplitude, omega)")
        elif need > TIGHT_SHARE * tau_d[i]:
            tight.append(f"{j}: the reference needs abs(tau) up to {need:.4g} N m with the nominal model (at t = {t:.3g} s), "
                         f"{100 * need / tau_d[i]:.0f} % of tau_d = {tau_d[i]:.4g}: little is left for the feedback "
                         f"(k3, the learning); raise tau_d or shrink or slow the reference")
    kind = approx_table.get("kind")
    if r.epsilon_lower > r.epsilon_declared and r.epsilon_lower > 0:
        for i, j in enumerate(names):
            if r.epsilon_joint[i] <= 0 or not math.isfinite(r.sup_f_hat[i]):
                continue
            head = (f"{j}: eps >= {r.epsilon_joint[i]:.4g}: abs(f) reaches {r.sup_f[i]:.4g} rad/s^2 over D (nominal "
                    f"model) but the projection box allows abs(f_hat) <= {r.sup_f_hat[i]:.4g}")
            if kind == "lwnn":
                need = approx_table["c_theta"] * r.sup_f[i] / r.sup_f_hat[i]
                rest.append(f"{head}; c_theta >= {need:.4g} lets f_hat reach it (a larger box also raises c/2: "
                            f"check again)")
            elif kind == "rbf" and approx_table.get("c_w"):
                need = approx_table["c_w"] * r.sup_f[i] / r.sup_f_hat[i]
                rest.append(f"{head}; c_w >= {need:.4g} lets f_hat reach it (check again)")
            else:
                rest.append(f"{head}; an approximator that can represent f (e.g. the LWNN) lowers it")
    for c in r.sampled:
        if c.verdict == "holds":
            continue
        if not math.isfinite(c.required):
            rest.append("sampled data: the sub-level set is the whole barrier set (rho = 1), where xi' is unbounded: "
                        "lower V_bar (V(0), c/2 or eps) first")
            break
        where = (f"abs(e2) = rho k2, where xi' is {r.xi_gain_ratio:.3g} x its value at e2 = 0" if "e1-e2" not in c.condition
                 else "abs(e1) = rho k1, e2 = 0")
        rest.append(f"sampled data: {c.condition.split(' <=')[0]} = {c.required:.3g} > {c.bound:g} ({c.joint}) at {where} "
                    f"(rho = {r.rho:.4g}): shrink the sub-level set (start closer to y_d, a smaller V(0) or eps) or raise "
                    f"the control rate (dt = {res.control_dt:.3g} s)")
    if r.omega_dt > OMEGA_DT_WARN:
        k3 = np.asarray(g["k3"], float)
        rest.append(f"omega dt = {r.omega_dt:.3g} along y_d at e = 0 (> {OMEGA_DT_WARN}): raise the control rate "
                    f"(smaller sim.timestep) or scale k3 by {OMEGA_DT_WARN / r.omega_dt:.3g} (to "
                    f"[{', '.join(f'{x:.4g}' for x in k3 * OMEGA_DT_WARN / r.omega_dt)}]; omega scales with k3/k2)")
    return over + tight + rest
