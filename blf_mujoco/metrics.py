"""Metrics of one run, accumulated online over every control period (one code path for every
caller: the runner and the environments feed :class:`Accumulator` the loop's blocks).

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


def _lst(x) -> list:
    return [float(v) for v in np.atleast_1d(x)]


#: Most reference periods reported per period (rms_e1_by_period, rms_f_tilde_by_period).
MAX_PERIODS = 10_000


class _Rms:
    """Root mean square over time per column, NaN entries skipped (a breach row's uncomputed
    signals); NaN where a column has no value."""

    def __init__(self, n: int):
        self.sq = np.zeros(n)
        self.count = np.zeros(n, dtype=np.int64)

    def add(self, x: np.ndarray) -> None:
        if not len(x):
            return
        sq = np.einsum("ij,ij->j", x, x)
        if np.isnan(sq).any():  # rare (a breach row): skip the NaN entries
            ok = ~np.isnan(x)
            sq = np.sum(np.where(ok, x * x, 0.0), axis=0)
            self.count += ok.sum(axis=0)
        else:
            self.count += len(x)
        self.sq += sq

    def value(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, np.sqrt(self.sq / np.maximum(self.count, 1)), np.nan)


class _MaxAbs:
    def __init__(self, n: int):
        self.v = np.full(n, -np.inf)

    def add(self, x: np.ndarray) -> None:
        if len(x):
            top = np.maximum(np.max(x, axis=0), -np.min(x, axis=0))
            if np.isnan(top).any():  # rare (a breach row): NaN entries skipped
                top = np.nanmax(np.where(np.isnan(x), -np.inf, np.abs(x)), axis=0)
            self.v = np.fmax(self.v, top)

    def value(self) -> np.ndarray:
        return np.where(self.v == -np.inf, np.nan, self.v)


class _Moments:
    """Count, mean and sum of squared deviations (Chan et al.'s merge), for a variance; and the
    plain sum of a second signal's squares (NaN propagates) for a mean square."""

    def __init__(self, n: int):
        self.count = 0
        self.mean = np.zeros(n)
        self.m2 = np.zeros(n)
        self.sq = np.zeros(n)

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        m = len(x)
        if not m:
            return
        mean_b = np.mean(x, axis=0)
        m2_b = np.sum((x - mean_b) ** 2, axis=0)
        total = self.count + m
        delta = mean_b - self.mean
        self.mean = self.mean + delta * (m / total)
        self.m2 = self.m2 + m2_b + delta**2 * (self.count * m / total)
        self.count = total
        self.sq = self.sq + np.sum(y * y, axis=0)


class Accumulator:
    """The metrics of one run, accumulated block by block over every control period.

    ``constraints`` use the sign rule of :mod:`blf_mujoco.constraints`; ``period`` (s) is the
    reference's common period, or None. Feed it with :meth:`update` (dicts of column blocks: t
    (m,), per-joint columns (m, n), counters (m,)), then read :meth:`result`.
    """

    def __init__(self, n: int, constraints: list[BoxConstraint], settle_time: float,
                 period: float | None, signals: tuple[str, ...]):
        self.n = n
        self.settle_time = float(settle_time)
        self.period = period
        self.signals = set(signals)
        by_name = {c.name: c for c in constraints}
        self.tau_c = by_name["tau_cmd"]
        self.constraints = [(key, by_name[sig], sig) for key, sig in CONSTRAINT_KEYS.items()
                            if sig in by_name and sig in self.signals]
        self.rows = 0
        self.t_last = None
        z = lambda: np.zeros(n, dtype=np.int64)  # noqa: E731
        self.viol = {key: z() for key, _, _ in self.constraints}
        self.near = {key: z() for key, _, _ in self.constraints}
        self.margin = {key: np.full(n, np.inf) for key, _, _ in self.constraints}
        self.margin_rows = {key: 0 for key, _, _ in self.constraints}
        self.sat = z()
        self.sat_rows = 0
        self.rms = {k: _Rms(n) for k in ("e1", "e1_settled", "f_tilde_settled", "eff_settled", "f_settled")}
        self.maxabs = {k: _MaxAbs(n) for k in ("e1", "e1_settled", "e2", "e3", "q", "qd", "tau_cmd")}
        self.f_moments = _Moments(n)
        self.windows: dict[int, tuple[_Rms, _Rms]] = {}
        self.active_sum = 0.0
        self.fields_final = None

    def update(self, cols: dict[str, np.ndarray]) -> None:
        t = cols["t"]
        m = len(t)
        if not m:
            return
        self.rows += m
        self.t_last = float(t[-1])
        settled = t > self.settle_time
        e1 = cols["q"] - cols["yd"]  # tracking on the true state (the controller's e1 is a barrier)
        self.rms["e1"].add(e1)
        self.rms["e1_settled"].add(e1[settled])
        self.maxabs["e1"].add(e1)
        self.maxabs["e1_settled"].add(e1[settled])
        for name in ("e2", "e3"):
            if name in self.signals:
                self.maxabs[name].add(cols[name])
        for name in ("q", "qd", "tau_cmd"):
            self.maxabs[name].add(cols[name])
        for key, c, sig in self.constraints:
            x = cols[sig]
            if not np.isfinite(x).all():
                x = x[np.isfinite(x).all(axis=1)]  # a breached run's last torque row is NaN
            g = c.g(x)
            self.viol[key] += np.count_nonzero((g >= 0) if c.strict else (g > 0), axis=0)
            margin = -g / c.bound
            self.near[key] += np.count_nonzero((margin >= 0) & (margin < 0.05), axis=0)
            if len(x):
                self.margin[key] = np.minimum(self.margin[key], np.min(margin, axis=0))
                self.margin_rows[key] += len(x)
        tc = cols["tau_cmd"]
        if not np.isfinite(tc).all():
            tc = tc[np.isfinite(tc).all(axis=1)]
        self.sat += (np.abs(tc) > self.tau_c.bound).sum(axis=0)
        self.sat_rows += len(tc)
        has_fhat = "f_hat" in self.signals
        if has_fhat:
            f = cols["f"][settled]
            ft = f - cols["f_hat"][settled]
            self.rms["f_tilde_settled"].add(ft)
            self.f_moments.add(f, ft)
            if "minv_e3" in self.signals:
                self.rms["eff_settled"].add(ft + cols["minv_e3"][settled])
            self.rms["f_settled"].add(f)
        if self.period is not None:
            P = self.period
            p = np.floor(t / P)
            p = p - (t < p * P) + (t >= (p + 1) * P)  # the window [p P, (p + 1) P) exactly
            ft_all = cols["f"] - cols["f_hat"] if has_fhat else None
            for w in np.unique(p):
                w = int(w)
                if w >= MAX_PERIODS:
                    break
                rows = p == w
                acc = self.windows.setdefault(w, (_Rms(self.n), _Rms(self.n)))
                acc[0].add(e1[rows])
                if has_fhat:
                    acc[1].add(ft_all[rows])
        self.active_sum += float(np.sum(cols["n_active"]))
        self.fields_final = int(cols["n_fields"][-1])

    def result(self, dt: float, steps_planned: int, stop_reason: str | None, diverged: bool,
               wall_time_s: float, controller_summary: dict, warnings: dict[str, int],
               status_override: str | None = None) -> dict:
        """The metrics (fields documented in docs/outputs.md)."""
        m: dict = {}
        violations = {key: [int(v) for v in self.viol[key]] for key, _, _ in self.constraints}
        any_violation = any(sum(v) for v in violations.values())
        if status_override is not None:
            status = status_override
        elif diverged:
            status = "diverged"
        elif stop_reason is not None or any_violation:
            status = "breached"
        else:
            status = "ok"
        m["status"] = status
        m["stop_reason"] = stop_reason
        m["t_end"] = float(self.t_last + dt) if self.rows else 0.0
        m["steps"] = self.rows
        m["steps_planned"] = steps_planned
        m["settle_time"] = self.settle_time
        m["rms_e1"] = _lst(self.rms["e1"].value())
        m["rms_e1_settled"] = _lst(self.rms["e1_settled"].value())
        m["max_abs_e1"] = _lst(self.maxabs["e1"].value())
        m["max_abs_e1_settled"] = _lst(self.maxabs["e1_settled"].value())
        for name in ("e2", "e3"):
            if name in self.signals:
                m[f"max_abs_{name}"] = _lst(self.maxabs[name].value())
        m["max_abs_q"] = _lst(self.maxabs["q"].value())
        m["max_abs_qd"] = _lst(self.maxabs["qd"].value())
        m["max_abs_tau"] = _lst(self.maxabs["tau_cmd"].value())
        m["violations"] = violations
        m["min_margin"] = {key: (_lst(self.margin[key]) if self.margin_rows[key] else None)
                           for key, _, _ in self.constraints}
        m["near_active_steps"] = {key: [int(v) for v in self.near[key]] for key, _, _ in self.constraints}
        m["saturated_fraction"] = _lst(self.sat / self.sat_rows) if self.sat_rows else None
        if "f_hat" in self.signals:
            fm = self.f_moments
            m["rms_f_tilde_settled"] = _lst(self.rms["f_tilde_settled"].value())
            with np.errstate(divide="ignore", invalid="ignore"):
                var = fm.m2 / fm.count if fm.count else np.full(self.n, np.nan)
                m["nmse_f_settled"] = _lst((fm.sq / fm.count) / var) if fm.count else _lst(var)
            if "minv_e3" in self.signals:
                # e2' contains f - f_hat + M^-1 e3: e3 also carries part of f (docs/errata.md#o2).
                m["rms_f_tilde_eff_settled"] = _lst(self.rms["eff_settled"].value())
            m["rms_f_settled"] = _lst(self.rms["f_settled"].value())
        if self.period is not None:
            # Per period of the reference: does learning make the second period better than the first?
            ws = sorted(self.windows)
            m["reference_period"] = float(self.period)
            m["rms_e1_by_period"] = [_lst(self.windows[w][0].value()) for w in ws]
            if "f_hat" in self.signals:
                m["rms_f_tilde_by_period"] = [_lst(self.windows[w][1].value()) for w in ws]
        has_nn = controller_summary.get("neurons", 0) > 0  # fields exist only for an approximator with neurons
        if has_nn and self.rows:
            m["active_fields_mean"] = self.active_sum / self.rows
            m["fields_final"] = self.fields_final
        m.update(dict(controller_summary.items()))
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
