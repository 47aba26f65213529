"""Metrics of one run, computed from its recorded time series (one code path for every caller).

Per-joint metrics are lists of length n. Constraint metrics use the sign rule of
:mod:`blf_mujoco.constraints`. "Settled" means t > settle_time. Fields are documented in
``docs/outputs.md``.
"""

from __future__ import annotations

import math

import numpy as np

from blf_mujoco.constraints import BoxConstraint

#: Constraint names as they appear in ``violations`` / ``min_margin``, and the signal each bounds.
CONSTRAINT_KEYS = {"q": "q", "qd": "qd", "tau": "tau_cmd", "e1": "e1", "e2": "e2", "e3": "e3"}


def _rms(x: np.ndarray) -> np.ndarray:
    """Root mean square over time; rows with NaN (a breach row's uncomputed signals) are skipped."""
    return np.sqrt(np.nanmean(x**2, axis=0)) if len(x) else np.full(x.shape[1:], np.nan)


def _maxabs(x: np.ndarray) -> np.ndarray:
    return np.nanmax(np.abs(x), axis=0) if len(x) else np.full(x.shape[1:], np.nan)


def _lst(x) -> list:
    return [float(v) for v in np.atleast_1d(x)]


def compute(
    series: dict[str, np.ndarray],
    constraints: list[BoxConstraint],
    settle_time: float,
    dt: float,
    steps_planned: int,
    stop_reason: str | None,
    diverged: bool,
    wall_time_s: float,
    controller_summary: dict,
    warnings: dict[str, int],
    period: float | None = None,
) -> dict:
    t = series["t"]
    steps = len(t)
    settled = t > settle_time
    # Tracking is scored on the true state; the controller's own e1 (from the measured q) is a
    # barrier signal, counted under violations/min_margin "e1".
    e1 = series["q"] - series["yd"]
    by_name = {c.name: c for c in constraints}

    m: dict = {}
    violations, min_margin, near_active = {}, {}, {}
    for key, signal in CONSTRAINT_KEYS.items():
        c = by_name.get(signal)
        if c is None or signal not in series:
            continue
        x = series[signal]
        finite_rows = np.isfinite(x).all(axis=1)  # a breached run's last torque row is NaN
        violations[key] = [int(v) for v in c.is_violated(x[finite_rows]).sum(axis=0)]
        min_margin[key] = _lst(np.min(c.margin(x[finite_rows]), axis=0)) if finite_rows.any() else None
        near_active[key] = [int(v) for v in c.near_active(x[finite_rows]).sum(axis=0)]
    any_violation = any(sum(v) for v in violations.values())
    if diverged:
        status = "diverged"
    elif stop_reason is not None or any_violation:
        status = "breached"
    else:
        status = "ok"

    m["status"] = status
    m["stop_reason"] = stop_reason
    m["t_end"] = float(t[-1] + dt) if steps else 0.0
    m["steps"] = steps
    m["steps_planned"] = steps_planned
    m["settle_time"] = float(settle_time)
    m["rms_e1"] = _lst(_rms(e1))
    m["rms_e1_settled"] = _lst(_rms(e1[settled]))
    m["max_abs_e1"] = _lst(_maxabs(e1))
    m["max_abs_e1_settled"] = _lst(_maxabs(e1[settled]))
    for name in ("e2", "e3"):
        if name in series:
            m[f"max_abs_{name}"] = _lst(_maxabs(series[name]))
    m["max_abs_q"] = _lst(_maxabs(series["q"]))
    m["max_abs_qd"] = _lst(_maxabs(series["qd"]))
    m["max_abs_tau"] = _lst(_maxabs(series["tau_cmd"]))
    m["violations"] = violations
    m["min_margin"] = min_margin
    m["near_active_steps"] = near_active
    tau_c = by_name["tau_cmd"]
    tc = series["tau_cmd"]
    rows = np.isfinite(tc).all(axis=1)
    m["saturated_fraction"] = _lst(np.mean(np.abs(tc[rows]) > tau_c.bound, axis=0)) if rows.any() else None

    if "f_hat" in series:
        f = series["f"][settled]
        f_tilde = f - series["f_hat"][settled]
        m["rms_f_tilde_settled"] = _lst(_rms(f_tilde))
        var = np.var(f, axis=0) if len(f) else np.full(f.shape[1:], np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            m["nmse_f_settled"] = _lst(np.mean(f_tilde**2, axis=0) / var) if len(f) else _lst(var)
        if "minv_e3" in series:
            # e2' contains f - f_hat + M^-1 e3: e3 also carries part of f (NOTES obs. 2).
            eff = f_tilde + series["minv_e3"][settled]
            m["rms_f_tilde_eff_settled"] = _lst(_rms(eff))
        m["rms_f_settled"] = _lst(_rms(f))
    if period is not None:
        # Per period of the reference: does learning make the second period better than the first?
        k = int(np.floor(t[-1] / period + 1e-9)) if steps else 0
        windows = [(t >= p * period) & (t < (p + 1) * period) for p in range(max(k, 0) + 1)]
        windows = [w for w in windows if w.any()]
        m["reference_period"] = float(period)
        m["rms_e1_by_period"] = [_lst(_rms(e1[w])) for w in windows]
        if "f_hat" in series:
            ft = series["f"] - series["f_hat"]
            m["rms_f_tilde_by_period"] = [_lst(_rms(ft[w])) for w in windows]
    has_nn = controller_summary.get("neurons", 0) > 0  # fields exist only for an approximator with neurons
    if has_nn and "n_active" in series and len(series["n_active"]):
        m["active_fields_mean"] = float(np.mean(series["n_active"]))
    if has_nn and "n_fields" in series and len(series["n_fields"]):
        m["fields_final"] = int(series["n_fields"][-1])
    m.update({k: v for k, v in controller_summary.items()})
    m["mujoco_warnings"] = dict(warnings)
    m["wall_time_s"] = float(wall_time_s)
    m["realtime_factor"] = float(m["t_end"] / wall_time_s) if wall_time_s > 0 else None
    return m


def jsonable(obj):
    """NaN and inf become None (JSON has neither); numpy scalars become Python numbers."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
