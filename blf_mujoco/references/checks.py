"""A reference against the constraint box (eq. 3), by sampling: for a kind without a closed form
(:meth:`~blf_mujoco.references.Reference.extremes` None), and wherever a closed form gives
non-finite values, y_d is sampled every ``dt`` over [0, t_end] (t_end included) and its worst
excursion reported with its instant. :func:`box_problems` turns extremes, closed form or sampled,
into the problems :meth:`~blf_mujoco.references.Reference.check` returns."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from blf_mujoco.references.sample import RefSample


class Reference(Protocol):
    """What the checks need of a reference (:class:`blf_mujoco.references.Reference`, which calls
    them): its joint count, the key its problems are reported on, one instant and a block."""

    n: int
    check_key: str

    def sample(self, t: float, out: RefSample) -> RefSample: ...
    def fill(self, k0: int, dt: float, yd: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray) -> None: ...

#: Sampling step (s) of :meth:`Reference.check` and :meth:`Reference.peak_acceleration`.
CHECK_DT = 1e-3


def box_problems(key: str, n: int, A, tA, Y, tY, b1, b2) -> list[tuple[str, str]]:
    """The problems of :meth:`Reference.check` from the extremes (A at tA, Y at tY; NaN: no time)."""
    b1 = np.broadcast_to(np.asarray(b1, float), (n,))
    b2 = np.broadcast_to(np.asarray(b2, float), (n,))
    at = lambda t: f" at t = {t:.4g} s" if np.isfinite(t) else ""  # noqa: E731
    problems = []
    for j in range(n):
        if not A[j] <= b1[j]:
            problems.append((key, f"y_d[{j}] leaves the position box: abs(y_d - q_center) reaches "
                                  f"{A[j]:.4g} > b1 = {b1[j]:.4g} rad{at(tA[j])}"))
    for j in range(n):
        if not Y[j] <= b2[j]:
            problems.append((key, f"y_d'[{j}] exceeds the velocity bound: abs(y_d') reaches "
                                  f"{Y[j]:.4g} > b2 = {b2[j]:.4g} rad/s{at(tY[j])}"))
    return problems


def dense_samples(ref: Reference, t_end: float, dt: float):
    """Yield (t, yd, yd_dot, yd_ddot) blocks sampled every ``dt`` over [0, t_end] (t_end included)."""

    steps = int(np.floor(t_end / dt + 1e-9)) + 1
    block = 4096
    bufs = [np.zeros((block, ref.n)) for _ in range(3)]
    for k0 in range(0, steps, block):
        b = min(block, steps - k0)
        views = [x[:b] for x in bufs]
        ref.fill(k0, dt, *views)
        yield (k0 + np.arange(b)) * dt, *views
    if (steps - 1) * dt < t_end:  # the end itself
        views = [np.zeros((1, ref.n)) for _ in range(3)]
        s = ref.sample(float(t_end), RefSample(ref.n))
        views[0][0], views[1][0], views[2][0] = s.yd, s.yd_dot, s.yd_ddot
        yield np.array([float(t_end)]), *views


def sampled_check(ref: Reference, t_end: float, q_center, b1, b2, dt: float) -> list[tuple[str, str]]:
    """:meth:`Reference.check` by samples every ``dt`` (s): the worst abs(y_d - q_center) and
    abs(y_d') per joint, and where; a non-finite sample is one problem saying where."""
    with np.errstate(all="ignore"):  # non-finite samples are reported as a problem, not warned about
        return _check_samples(ref, t_end, q_center, b1, b2, dt)


def _check_samples(ref: Reference, t_end: float, q_center, b1, b2, dt: float) -> list[tuple[str, str]]:
    n = ref.n
    q_center = np.broadcast_to(np.asarray(q_center, float), (n,))
    b1 = np.broadcast_to(np.asarray(b1, float), (n,))
    b2 = np.broadcast_to(np.asarray(b2, float), (n,))
    worst_q, worst_v = np.full(n, -np.inf), np.full(n, -np.inf)
    at_q, at_v = np.zeros(n), np.zeros(n)
    for t, yd, yd_dot, yd_ddot in dense_samples(ref, t_end, dt):
        bad = ~(np.isfinite(yd) & np.isfinite(yd_dot) & np.isfinite(yd_ddot))
        if bad.any():  # e.g. a degenerate table: NaN would pass every comparison below
            r, j = np.argwhere(bad)[0]
            return [(ref.check_key, f"y_d[{j}] or its derivatives are not finite at t = {t[r]:.4g} s")]
        dq = np.abs(yd - q_center)
        dv = np.abs(yd_dot)
        for arr, worst, at in ((dq, worst_q, at_q), (dv, worst_v, at_v)):
            i = np.argmax(arr, axis=0)
            m = arr[i, np.arange(n)]
            better = m > worst
            worst[better], at[better] = m[better], t[i][better]
    return box_problems(ref.check_key, n, worst_q, at_q, worst_v, at_v, b1, b2)


def sampled_peak_acceleration(ref: Reference, t_end: float, dt: float) -> np.ndarray:
    """:meth:`Reference.peak_acceleration` by samples every ``dt`` (s): max abs(y_d'') per joint."""
    peak = np.zeros(ref.n)
    for _, _, _, yd_ddot in dense_samples(ref, t_end, dt):
        peak = np.maximum(peak, np.abs(yd_ddot).max(axis=0))
    return peak
