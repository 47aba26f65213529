"""Metrics of one run, accumulated online over every control period (one code path for every
caller: the runner and the environments feed :class:`Accumulator` the loop's blocks).

Per-joint metrics are lists of length n. Constraint metrics use the sign rule of
:mod:`blf_mujoco.constraints`. "Settled" means t > settle_time. Fields are documented in
``docs/outputs.md``.

What happened is counted by kind, each apart (docs/outputs.md, "Failure kinds"):

- a **violation**: the realised state left the box, abs(q - q_center) > b1 or abs(q') > b2
  (``violations``, ``violation_seconds``, ``violation_max_excess``, ``violation_first_time``); the
  applied torque cannot leave ctrlrange = +-tau_d, so it is never one;
- **saturation**: the commanded torque beyond tau_d, which the motor clamps (``saturation_steps``,
  ``saturated_fraction``, ``saturation_max_excess``): reported, not a failure;
- a **breakdown**: the controller's law was undefined (a barrier reached), with its time
  (``breakdown_time``): the run stopped there, or went on under the controller's declared fallback;
- **divergence** and **rejected** control, as the loop detects them.

A controller's own barriers (e1, e2, e3 of the BLF law) are its internals (``barrier_violations``,
``barrier_min_margin``), never a failure of their own: reaching e1's or e2's is the breakdown.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from blf_mujoco.constraints import BoxConstraint

#: Constraint names as they appear in the metrics, and the signal each bounds.
CONSTRAINT_KEYS = {"q": "q", "qd": "qd", "tau": "tau_cmd", "e1": "e1", "e2": "e2", "e3": "e3"}
#: The box on the realised state: leaving it is a violation (a failure).
STATE_KEYS = ("q", "qd")
#: The margins reported for the box and the commanded torque (its activity).
BOX_KEYS = ("q", "qd", "tau")
#: A controller's own barriers: its internals.
BARRIER_KEYS = ("e1", "e2", "e3")
#: Failure kinds (``failures``), and the status each gives, in order of precedence.
FAILURE_KINDS = ("rejected", "divergence", "error", "breakdown", "violation")
STATUS_OF = {"rejected": "rejected", "divergence": "diverged", "error": "error", "breakdown": "breakdown",
             "violation": "violated"}
#: Every status a run can end with.
STATUSES = ("ok", "violated", "breakdown", "error", "diverged", "rejected")


def _lst(x) -> list:
    return [float(v) for v in np.atleast_1d(x)]


#: Most reference periods reported per period (rms_e1_by_period, rms_f_tilde_by_period).
MAX_PERIODS = 10_000


class Acc(NamedTuple):
    """The running sums of :class:`Accumulator` (arrays updated in place by :func:`_accumulate`)."""

    rms_sq: np.ndarray  # (9, n): e1, e1 settled, f - f_hat settled, + M_n^-1 e3 settled, f settled,
    #                     f_u - f_hat settled, f_u settled, f - f_hat + M^-1 e3 (true M) settled,
    #                     f_u - f_hat + M_n^-1 e3 settled
    rms_cnt: np.ndarray  # (9, n) int64, entries that were not NaN
    maxabs: np.ndarray  # (7, n): e1, e1 settled, e2, e3, q, qd, tau_cmd (-inf: none yet)
    viol: np.ndarray  # (c, n) int64, per constraint
    near: np.ndarray  # (c, n) int64
    margin: np.ndarray  # (c, n), smallest margin (inf: none yet)
    excess: np.ndarray  # (c, n), largest g = abs(x - c) - b over the violated rows (0: none)
    first: np.ndarray  # (c, n), the first t with the constraint violated (-1: never)
    yd_lo: np.ndarray  # (n,) smallest y_d (rad)
    yd_hi: np.ndarray  # (n,) largest y_d (rad)
    margin_rows: np.ndarray  # (c,) int64, rows with every entry finite
    sat: np.ndarray  # (n,) int64, |tau_cmd| > tau_d
    f_count: np.ndarray  # (1,) int64: settled rows with f_hat
    f_mean: np.ndarray  # (n,) Welford's running mean of f
    f_m2: np.ndarray  # (n,) and sum of squared deviations
    ft_sq: np.ndarray  # (n,) sum of (f - f_hat)^2 over the rows where it is defined
    ft_cnt: np.ndarray  # (n,) int64, those rows
    win_sq: np.ndarray  # (MAX_PERIODS, 5, n): per reference period, e1, f - f_hat, f, f_u - f_hat, f_u
    win_cnt: np.ndarray  # (MAX_PERIODS, 5, n) int64
    win_seen: np.ndarray  # (MAX_PERIODS,) bool
    scalars: np.ndarray  # rows, sat_rows, active_sum, fields_final, t_last


class Columns(NamedTuple):
    """Offsets of the columns :func:`_accumulate` reads in a record row (-1: absent)."""

    t: int
    q: int
    qd: int
    yd: int
    tau_cmd: int
    f: int
    e2: int
    e3: int
    f_hat: int
    minv_e3: int
    n_active: int
    n_fields: int
    qdd: int
    minv_tau: int
    minv_e3_true: int


@njit(cache=True)
def period_window(t, period):
    """The reference period (window) that the instant t (s) belongs to: p with p P <= t < (p + 1) P,
    exactly (floor(t / P) corrected where t / P rounds across an integer); the one rule for the
    metrics' per-period figures and the loop's per-period parameter change."""
    p = math.floor(t / period)
    if t < p * period:
        p -= 1
    elif t >= (p + 1) * period:
        p += 1
    return int(p)


def needs_qdd(signals) -> bool:
    """Whether the plant's q'' (the ``qdd`` column) scores anything for a run whose record columns
    are ``signals``: f_u = q'' - M_n^-1 tau_a against f_hat (docs/composite.md) needs ``minv_tau``
    and ``f_hat``. Elsewhere the loop does not compute q'' and the column is not recorded."""
    return {"minv_tau", "f_hat"} <= set(signals)


def needs_minv_e3_true(signals) -> bool:
    """Whether M^-1 e3 with the plant's true M (the ``minv_e3_true`` column) scores anything for a
    run whose record columns are ``signals``: the effective estimate f_hat - M^-1 e3 of a controller
    that records e3, its own M_n^-1 e3 (``minv_e3``) and f_hat (the BLF law). Elsewhere the loop does
    not compute it and the column is not recorded."""
    return {"e3", "minv_e3", "f_hat"} <= set(signals)


@njit(cache=True)
def _acc_rms(acc_sq, acc_cnt, j, i, x):
    if x == x:  # not NaN
        acc_sq[j, i] += x * x
        acc_cnt[j, i] += 1


@njit(cache=True)
def _acc_max(maxabs, j, i, x):
    a = abs(x)
    if a > maxabs[j, i]:  # False for NaN: skipped
        maxabs[j, i] = a


@njit(cache=True)
def _accumulate(rows, c, con_off, con_bound, con_center, con_strict, tau_bound, settle, period, acc):
    """Add the rows of one record block (the loop's raw rows) to the running sums ``acc``.

    The named tuples are unpacked once, by field name (a field read from a tuple in the inner loop
    costs a reference-count update each time)."""
    n = tau_bound.shape[0]
    rms_sq, rms_cnt, maxabs, sc = acc.rms_sq, acc.rms_cnt, acc.maxabs, acc.scalars
    viol, near, margin, margin_rows, sat = acc.viol, acc.near, acc.margin, acc.margin_rows, acc.sat
    excess, first, yd_lo, yd_hi = acc.excess, acc.first, acc.yd_lo, acc.yd_hi
    f_count, f_mean, f_m2, ft_sq, ft_cnt = acc.f_count, acc.f_mean, acc.f_m2, acc.ft_sq, acc.ft_cnt
    win_sq, win_cnt, win_seen = acc.win_sq, acc.win_cnt, acc.win_seen
    ct, cq, cqd, cyd, ctau, cf = c.t, c.q, c.qd, c.yd, c.tau_cmd, c.f
    ce2, ce3, cfh, cme3, cna, cnf = c.e2, c.e3, c.f_hat, c.minv_e3, c.n_active, c.n_fields
    cqdd, cmt, cme3t = c.qdd, c.minv_tau, c.minv_e3_true
    fu_on = cfh >= 0 and cqdd >= 0 and cmt >= 0  # f_u = q'' - M_n^-1 tau_a (docs/composite.md)
    n_con = con_off.shape[0]
    windows = win_seen.shape[0]
    for r in range(rows.shape[0]):
        row = rows[r]
        t = row[ct]
        settled = t > settle
        for i in range(n):
            e1 = row[cq + i] - row[cyd + i]  # tracking on the true state
            _acc_rms(rms_sq, rms_cnt, 0, i, e1)
            _acc_max(maxabs, 0, i, e1)
            if settled:
                _acc_rms(rms_sq, rms_cnt, 1, i, e1)
                _acc_max(maxabs, 1, i, e1)
            if ce2 >= 0:
                _acc_max(maxabs, 2, i, row[ce2 + i])
            if ce3 >= 0:
                _acc_max(maxabs, 3, i, row[ce3 + i])
            _acc_max(maxabs, 4, i, row[cq + i])
            _acc_max(maxabs, 5, i, row[cqd + i])
            _acc_max(maxabs, 6, i, row[ctau + i])
            y = row[cyd + i]
            if y < yd_lo[i]:
                yd_lo[i] = y
            if y > yd_hi[i]:
                yd_hi[i] = y
        for j in range(n_con):  # constraints, on rows where every entry is finite
            o = con_off[j]
            finite = True
            for i in range(n):
                if not math.isfinite(row[o + i]):
                    finite = False
            if not finite:  # a breached run's last torque row is NaN
                continue
            margin_rows[j] += 1
            strict = con_strict[j]
            for i in range(n):
                g = abs(row[o + i] - con_center[j, i]) - con_bound[j, i]  # g <= 0: satisfied
                if (g >= 0.0) if strict else (g > 0.0):
                    viol[j, i] += 1
                    if g > excess[j, i]:
                        excess[j, i] = g
                    if first[j, i] < 0.0:
                        first[j, i] = t
                m = -g / con_bound[j, i]  # 1 at the centre, 0 on the boundary
                if m >= 0.0 and m < 0.05:
                    near[j, i] += 1
                if m < margin[j, i]:
                    margin[j, i] = m
        finite = True
        for i in range(n):
            if not math.isfinite(row[ctau + i]):
                finite = False
        if finite:
            sc[1] += 1
            for i in range(n):
                if abs(row[ctau + i]) > tau_bound[i]:
                    sat[i] += 1
        if cfh >= 0 and settled:
            f_count[0] += 1
            cnt = f_count[0]
            for i in range(n):
                f = row[cf + i]
                ft = f - row[cfh + i]
                _acc_rms(rms_sq, rms_cnt, 2, i, ft)
                if cme3 >= 0:
                    _acc_rms(rms_sq, rms_cnt, 3, i, ft + row[cme3 + i])
                if cme3t >= 0:  # e3's share of the true q'' is M^-1 e3 with the plant's M
                    _acc_rms(rms_sq, rms_cnt, 7, i, ft + row[cme3t + i])
                _acc_rms(rms_sq, rms_cnt, 4, i, f)
                if fu_on:
                    fu = row[cqdd + i] - row[cmt + i]
                    _acc_rms(rms_sq, rms_cnt, 5, i, fu - row[cfh + i])
                    _acc_rms(rms_sq, rms_cnt, 6, i, fu)
                    if cme3 >= 0:  # f_u carries (M^-1 - M_n^-1) tau_a: against it, e3 acts as M_n^-1 e3
                        _acc_rms(rms_sq, rms_cnt, 8, i, fu - row[cfh + i] + row[cme3 + i])
                delta = f - f_mean[i]
                f_mean[i] += delta / cnt
                f_m2[i] += delta * (f - f_mean[i])
                if ft == ft:  # a breach row's f_hat is NaN: skipped, as in the rms
                    ft_sq[i] += ft * ft
                    ft_cnt[i] += 1
        if period > 0.0:
            w = period_window(t, period)
            if 0 <= w < windows:
                win_seen[w] = True
                for i in range(n):
                    x = row[cq + i] - row[cyd + i]
                    if x == x:
                        win_sq[w, 0, i] += x * x
                        win_cnt[w, 0, i] += 1
                    if cfh >= 0:
                        fh = row[cfh + i]
                        x = row[cf + i] - fh
                        if x == x:  # the rows where f_hat is defined, for f too (the ratio's)
                            win_sq[w, 1, i] += x * x
                            win_cnt[w, 1, i] += 1
                            x = row[cf + i]
                            win_sq[w, 2, i] += x * x
                            win_cnt[w, 2, i] += 1
                        if fu_on:
                            fu = row[cqdd + i] - row[cmt + i]
                            x = fu - fh
                            if x == x:
                                win_sq[w, 3, i] += x * x
                                win_cnt[w, 3, i] += 1
                                win_sq[w, 4, i] += fu * fu
                                win_cnt[w, 4, i] += 1
        sc[2] += row[cna]
        sc[3] = row[cnf]
        sc[4] = t
        sc[0] += 1


def _ratios(num_sq: np.ndarray, den_sq: np.ndarray) -> list[float]:
    """sqrt(sum num^2 / sum den^2) per row (per period), the joints pooled; NaN where den is 0."""
    num, den = num_sq.sum(axis=1), den_sq.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return [float(v) for v in np.where(den > 0, np.sqrt(num / np.where(den > 0, den, 1.0)), np.nan)]


def _rms_value(sq: np.ndarray, cnt: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, np.sqrt(sq / np.maximum(cnt, 1)), np.nan)


class Accumulator:
    """The metrics of one run, accumulated block by block over every control period.

    ``constraints`` use the sign rule of :mod:`blf_mujoco.constraints`; ``period`` (s) is the
    reference's common period, or None. :meth:`update` takes a block of record rows (the loop's
    raw rows, laid out by ``layout``: :class:`blf_mujoco.recording.Layout`) and adds it, in one
    compiled pass; :meth:`result` gives the metrics.
    """

    def __init__(self, n: int, constraints: list[BoxConstraint], settle_time: float,
                 period: float | None, layout):
        self.n = n
        self.settle_time = float(settle_time)
        self.period = period
        self.signals = set(layout.names)
        by_name = {c.name: c for c in constraints}
        self.tau_c = by_name["tau_cmd"]
        self.constraints = [(key, by_name[sig], sig) for key, sig in CONSTRAINT_KEYS.items()
                            if sig in by_name and sig in self.signals]
        off = lambda name: layout.slices[name].start if name in layout.slices else -1  # noqa: E731
        self.cols = Columns(t=0, q=off("q"), qd=off("qd"), yd=off("yd"), tau_cmd=off("tau_cmd"), f=off("f"),
                            e2=off("e2"), e3=off("e3"), f_hat=off("f_hat"), minv_e3=off("minv_e3"),
                            n_active=layout.slices["n_active"], n_fields=layout.slices["n_fields"],
                            qdd=off("qdd"), minv_tau=off("minv_tau"),
                            minv_e3_true=off("minv_e3_true") if needs_minv_e3_true(layout.names) else -1)
        nc = len(self.constraints)
        self.con_off = np.array([off(sig) for _, _, sig in self.constraints], dtype=np.int64)
        self.con_bound = np.array([np.broadcast_to(c.bound, (n,)) for _, c, _ in self.constraints]).reshape(nc, n)
        self.con_center = np.array([np.broadcast_to(c.center if c.center is not None else 0.0, (n,))
                                    for _, c, _ in self.constraints], dtype=float).reshape(nc, n)
        self.con_strict = np.array([c.strict for _, c, _ in self.constraints], dtype=np.bool_)
        self.tau_bound = np.broadcast_to(np.asarray(self.tau_c.bound, float), (n,)).copy()
        zi = lambda *shape: np.zeros(shape, dtype=np.int64)  # noqa: E731
        windows = MAX_PERIODS if period is not None else 1
        self.acc = Acc(rms_sq=np.zeros((9, n)), rms_cnt=zi(9, n), maxabs=np.full((7, n), -np.inf),
                       viol=zi(nc, n), near=zi(nc, n), margin=np.full((nc, n), np.inf), margin_rows=zi(nc),
                       excess=np.zeros((nc, n)), first=np.full((nc, n), -1.0),
                       yd_lo=np.full(n, np.inf), yd_hi=np.full(n, -np.inf),
                       sat=zi(n), f_count=zi(1), f_mean=np.zeros(n), f_m2=np.zeros(n), ft_sq=np.zeros(n), ft_cnt=zi(n),
                       win_sq=np.zeros((windows, 5, n)), win_cnt=zi(windows, 5, n),
                       win_seen=np.zeros(windows, dtype=np.bool_), scalars=np.zeros(5))

    @property
    def rows(self) -> int:
        return int(self.acc.scalars[0])

    def update(self, rows: np.ndarray) -> None:
        if len(rows):
            _accumulate(rows, self.cols, self.con_off, self.con_bound, self.con_center, self.con_strict,
                        self.tau_bound, self.settle_time, float(self.period or 0.0), self.acc)

    def result(self, dt: float, steps_planned: int, stop_reason: str | None, diverged: bool,
               wall_time_s: float, controller_summary: dict, warnings: dict[str, int],
               status_override: str | None = None, breakdown: dict | None = None) -> dict:
        """The metrics (fields documented in docs/outputs.md).

        ``status_override``: "rejected" or "error" (the loop knows those); ``breakdown``: the
        first breakdown, ``{"time" (s) or None, "steps", "reason"}``."""
        a, sc = self.acc, self.acc.scalars
        rows = int(sc[0])
        keys = [key for key, _, _ in self.constraints]
        index = {key: j for j, key in enumerate(keys)}
        m: dict = {}
        violations = {key: [int(v) for v in a.viol[index[key]]] for key in STATE_KEYS if key in index}
        bd = breakdown or {"time": None, "steps": 0, "reason": None}
        failures = {"rejected": status_override == "rejected", "divergence": bool(diverged),
                    "error": status_override == "error", "breakdown": bd["time"] is not None,
                    "violation": any(sum(v) for v in violations.values())}
        status = next((STATUS_OF[k] for k in FAILURE_KINDS if failures[k]), "ok")
        m["status"] = status
        m["failed"] = status != "ok"
        m["failures"] = failures
        m["stop_reason"] = stop_reason
        m["t_end"] = float(sc[4] + dt) if rows else 0.0
        m["steps"] = rows
        m["steps_planned"] = steps_planned
        m["settle_time"] = self.settle_time
        rms = _rms_value(a.rms_sq, a.rms_cnt)
        mx = np.where(a.maxabs == -np.inf, np.nan, a.maxabs)
        m["rms_e1"] = _lst(rms[0])
        m["rms_e1_settled"] = _lst(rms[1])
        m["max_abs_e1"] = _lst(mx[0])
        m["max_abs_e1_settled"] = _lst(mx[1])
        for j, name in ((2, "e2"), (3, "e3")):
            if name in self.signals:
                m[f"max_abs_{name}"] = _lst(mx[j])
        m["max_abs_q"] = _lst(mx[4])
        m["max_abs_qd"] = _lst(mx[5])
        m["max_abs_tau"] = _lst(mx[6])
        m["violations"] = violations
        m["violation_seconds"] = {k: [v * dt for v in vs] for k, vs in violations.items()}
        m["violation_max_excess"] = {k: _lst(a.excess[index[k]]) for k in violations}
        m["violation_first_time"] = {k: (float(np.min(f[f >= 0])) if (f := a.first[index[k]]).max() >= 0 else None)
                                     for k in violations}
        m["min_margin"] = {key: (_lst(a.margin[index[key]]) if a.margin_rows[index[key]] else None)
                           for key in BOX_KEYS if key in index}
        m["near_active_steps"] = {key: [int(v) for v in a.near[index[key]]] for key in BOX_KEYS if key in index}
        m["saturated_fraction"] = _lst(a.sat / sc[1]) if sc[1] else None
        m["saturation_steps"] = [int(v) for v in a.sat]
        m["saturation_max_excess"] = _lst(a.excess[index["tau"]]) if "tau" in index else None
        barriers = [k for k in BARRIER_KEYS if k in index]
        if barriers:
            m["barrier_violations"] = {k: [int(v) for v in a.viol[index[k]]] for k in barriers}
            m["barrier_min_margin"] = {k: (_lst(a.margin[index[k]]) if a.margin_rows[index[k]] else None)
                                       for k in barriers}
            m["barrier_near_active_steps"] = {k: [int(v) for v in a.near[index[k]]] for k in barriers}
        m["breakdown_time"] = bd["time"]
        m["breakdown_steps"] = int(bd["steps"])
        m["breakdown_reason"] = bd["reason"]
        amp = np.where(np.isfinite(a.yd_hi - a.yd_lo), 0.5 * (a.yd_hi - a.yd_lo), np.nan)
        m["reference_amplitude"] = _lst(amp)
        moving = amp > 1e-9
        m["rms_e1_normalised"] = float(np.mean(rms[0][moving] / amp[moving])) if moving.any() else None
        if "f_hat" in self.signals:
            count = int(a.f_count[0])
            m["rms_f_tilde_settled"] = _lst(rms[2])
            with np.errstate(divide="ignore", invalid="ignore"):
                var = a.f_m2 / count if count else np.full(self.n, np.nan)
                mse = np.where(a.ft_cnt > 0, a.ft_sq / np.maximum(a.ft_cnt, 1), np.nan)
                m["nmse_f_settled"] = _lst(mse / var) if count else _lst(var)
            if "minv_e3" in self.signals:
                # e2' contains f - f_hat + M^-1 e3: e3 also carries part of f (docs/errata.md#o2).
                m["rms_f_tilde_eff_settled"] = _lst(rms[3])
                if needs_minv_e3_true(self.signals):
                    # the same with M^-1 e3 of the plant's true M (minv_e3_true): right under model error
                    m["rms_f_tilde_eff_true_m_settled"] = _lst(rms[7])
            m["rms_f_settled"] = _lst(rms[4])
            if needs_qdd(self.signals):
                # f_u = q'' - M_n^-1 tau_a: what the nominal model leaves to f_hat (docs/composite.md)
                m["rms_f_u_tilde_settled"] = _lst(rms[5])
                m["rms_f_u_settled"] = _lst(rms[6])
                if "minv_e3" in self.signals:
                    m["rms_f_u_tilde_eff_settled"] = _lst(rms[8])
        if self.period is not None:
            # Per period of the reference: does learning make the second period better than the first?
            ws = np.flatnonzero(a.win_seen)
            win = _rms_value(a.win_sq[ws], a.win_cnt[ws])
            m["reference_period"] = float(self.period)
            m["rms_e1_by_period"] = [_lst(w[0]) for w in win]
            if "f_hat" in self.signals:
                m["rms_f_tilde_by_period"] = [_lst(w[1]) for w in win]
                m["rms_f_by_period"] = [_lst(w[2]) for w in win]
                # rms(f - f_hat) / rms(f), all joints pooled: is the network learning f?
                m["f_tilde_ratio_by_period"] = _ratios(a.win_sq[ws, 1], a.win_sq[ws, 2])
                if needs_qdd(self.signals):
                    m["rms_f_u_tilde_by_period"] = [_lst(w[3]) for w in win]
                    m["f_u_tilde_ratio_by_period"] = _ratios(a.win_sq[ws, 3], a.win_sq[ws, 4])
        has_nn = controller_summary.get("neurons", 0) > 0  # fields exist only for an approximator with neurons
        if has_nn and rows:
            m["active_fields_mean"] = float(sc[2]) / rows
            m["fields_final"] = int(sc[3])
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
