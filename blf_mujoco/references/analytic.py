"""Reference kinds in closed form: ``sinusoid`` and ``setpoint`` (y_d = offset + amplitude
sin(omega t + phase); the paper's y_d = 0.5 cos(0.2 t)) and ``multisine`` (a sum of sinusoids per
joint). y_d' and y_d'' are analytic (Assumption 3); their bounds A, Y and the extremes over a
horizon are closed form (the range of the sine over the phases swept), the multisine's proven by
its amplitude bounds or sampled and refined (:meth:`Multisine.check`)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from blf_mujoco import kernels
from blf_mujoco.references.base import Reference, ReferenceContext, RefSample, block_times, register_reference
from blf_mujoco.references.checks import CHECK_DT, box_problems, sampled_check
from blf_mujoco.schema import PerJoint, StrictModel


def _sin_range(th0, th1) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of sin over the phases between ``th0`` and ``th1`` (rad, arrays; either order), exact."""
    a, b = np.minimum(th0, th1), np.maximum(th0, th1)
    sa, sb = np.sin(a), np.sin(b)
    lo, hi = np.minimum(sa, sb), np.maximum(sa, sb)
    two_pi = 2 * np.pi
    peak = np.pi / 2 + two_pi * np.ceil((a - np.pi / 2) / two_pi)  # the first maximum at or after a
    trough = -np.pi / 2 + two_pi * np.ceil((a + np.pi / 2) / two_pi)
    full = (b - a) >= two_pi
    return np.where(full | (trough <= b), -1.0, lo), np.where(full | (peak <= b), 1.0, hi)


def _common_period(omegas: np.ndarray) -> float | None:
    """The common period of sinusoids of angular frequencies ``omegas`` (0 ones ignored) if their
    ratios are rational with small denominators, else None."""
    from fractions import Fraction
    from math import lcm

    w = np.unique(np.abs(omegas[omegas != 0]))
    if w.size == 0:
        return None
    w0 = float(w[0])
    den = 1
    for wi in w:
        r = float(wi) / w0
        f = Fraction(r).limit_denominator(64)
        if abs(r - float(f)) > 1e-9 * r:
            return None
        den = lcm(den, f.denominator)
    return float(2 * np.pi * den / w0)


# ------------------------------------------------------------------------------------- sinusoid
class Sinusoid(Reference):
    """y_d,i(t) = offset_i + amplitude_i * sin(omega_i t + phase_i).

    The paper's y_d = 0.5 cos(0.2 t) is amplitude 0.5, omega 0.2 rad/s, phase pi/2.
    """

    def __init__(self, amplitude, omega, phase, offset):
        self.amplitude = np.asarray(amplitude, dtype=float)  # rad
        self.omega = np.asarray(omega, dtype=float)  # rad/s
        self.phase = np.asarray(phase, dtype=float)  # rad
        self.offset = np.asarray(offset, dtype=float)  # rad
        self.n = len(self.amplitude)

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        kernels.sinusoid_block(k0, dt, self.amplitude, self.omega, self.phase, self.offset, yd, yd_dot, yd_ddot)

    def sample(self, t: float, out: RefSample) -> RefSample:
        kernels.sinusoid(t, self.amplitude, self.omega, self.phase, self.offset, out.yd, out.yd_dot, out.yd_ddot)
        return out

    def bounds(self):
        return np.abs(self.offset) + np.abs(self.amplitude), np.abs(self.amplitude * self.omega)

    def peak_acceleration(self, t_end: float, dt: float | None = None) -> np.ndarray:
        """max abs(y_d'') over [0, t_end] (closed form: abs(amplitude) omega^2 once a period is covered)."""
        lo, hi = _sin_range(self.phase, self.phase + self.omega * float(t_end))
        return np.abs(self.amplitude) * self.omega**2 * np.maximum(np.abs(lo), np.abs(hi))

    def extremes(self, t_end: float, q_center):
        """Closed form over [0, t_end]: the range of sin over the phases omega t + phase swept
        (the whole [-1, 1] once a period is covered)."""
        q_center = np.broadcast_to(np.asarray(q_center, float), (self.n,))
        th0, th1 = self.phase, self.phase + self.omega * float(t_end)
        lo, hi = _sin_range(th0, th1)
        d = self.offset - q_center
        A = np.maximum(np.abs(d + self.amplitude * lo), np.abs(d + self.amplitude * hi))
        lo, hi = _sin_range(th0 + np.pi / 2, th1 + np.pi / 2)  # cos
        aw = self.amplitude * self.omega
        Y = np.maximum(np.abs(aw * lo), np.abs(aw * hi))
        nan = np.full(self.n, np.nan)
        return A, nan, Y, nan

    def period(self):
        moving = (self.amplitude != 0) & (self.omega != 0)
        if not moving.any():
            return None
        w = np.abs(self.omega[moving])
        return float(2 * np.pi / w[0]) if np.allclose(w, w[0]) else None


class Setpoint(Sinusoid):
    """Constant y_d = value; y_d' = y_d'' = 0 (a sinusoid of zero amplitude)."""

    def __init__(self, value):
        value = np.asarray(value, dtype=float)  # rad
        zeros = np.zeros_like(value)
        super().__init__(zeros, zeros, zeros, value)
        self.value = value


class SinusoidRefCfg(StrictModel):
    kind: Literal["sinusoid"]
    amplitude: PerJoint  # rad
    omega: PerJoint  # rad/s
    phase: PerJoint = 0.0  # rad
    offset: PerJoint = 0.0  # rad


class SetpointRefCfg(StrictModel):
    kind: Literal["setpoint"]
    value: PerJoint  # rad


@register_reference("sinusoid", SinusoidRefCfg, "offset + amplitude sin(omega t + phase), per joint")
def _build_sinusoid(p: SinusoidRefCfg, ctx: ReferenceContext) -> Reference:
    return Sinusoid(p.amplitude, p.omega, p.phase, p.offset)


@register_reference("setpoint", SetpointRefCfg, "constant y_d = value")
def _build_setpoint(p: SetpointRefCfg, ctx: ReferenceContext) -> Reference:
    return Setpoint(p.value)


# ------------------------------------------------------------------------------------- multisine
class Multisine(Reference):
    """y_d,i(t) = offset_i + sum_j a_ij sin(w_ij t + phi_ij): ``amplitudes``, ``frequencies``
    (rad/s), ``phases`` (rad) are (n, m) arrays; m terms per joint (a zero amplitude pads)."""

    check_key = "reference.amplitudes"

    def __init__(self, offset, amplitudes, frequencies, phases):
        self.offset = np.asarray(offset, dtype=float)
        self.a = np.asarray(amplitudes, dtype=float)
        self.w = np.asarray(frequencies, dtype=float)
        self.p = np.asarray(phases, dtype=float)
        self.n = len(self.offset)
        # Per term j, contiguous length-n rows: the block loop runs over terms in a fixed order.
        self._terms = [(self.a[:, j].copy(), self.w[:, j].copy(), self.p[:, j].copy()) for j in range(self.a.shape[1])]
        self._aw = [a * w for a, w, _ in self._terms]
        self._aww = [a * w * w for a, w, _ in self._terms]

    def _fill_times(self, t, yd, yd_dot, yd_ddot) -> None:
        t = np.asarray(t, float)[:, None]
        yd[:] = self.offset
        yd_dot[:] = 0.0
        yd_ddot[:] = 0.0
        for (a, w, p), aw, aww in zip(self._terms, self._aw, self._aww):
            ph = w * t + p
            s, c = np.sin(ph), np.cos(ph)
            yd += a * s
            yd_dot += aw * c
            yd_ddot -= aww * s

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        self._fill_times(block_times(k0, dt, yd.shape[0]), yd, yd_dot, yd_ddot)

    def bounds(self):
        return np.abs(self.offset) + np.abs(self.a).sum(axis=1), np.abs(self.a * self.w).sum(axis=1)

    def period(self):
        return _common_period(self.w[self.a != 0])

    def _derivative(self, t: np.ndarray, d: int, j: int) -> np.ndarray:
        """The d-th time derivative of y_d,j at the instants t (the offset only in d = 0)."""
        a, w, p = self.a[j], self.w[j], self.p[j]
        out = (a * w ** d * np.sin(w * t[:, None] + p + d * np.pi / 2)).sum(axis=1)
        return out + self.offset[j] if d == 0 else out

    def check(self, t_end: float, q_center, b1, b2, dt: float | None = None) -> list[tuple[str, str]]:
        """No closed form, but nothing hides between samples. Per joint and bound, the amplitude
        bound (abs(offset - q_center) + sum abs(a) for y_d, sum abs(a w) for y_d') proves it where
        it fits; else g = y_d - q_center (or y_d') is sampled every ``dt`` over [0, t_end] (one
        period where the terms have a common one): a sample beyond the bound is a problem, and
        around each sample t_s (half a step either side, delta) abs(g) <= abs(g(t_s)) +
        abs(g'(t_s)) delta + L delta^2 / 2 with L = sum abs(a) w^2 (w^3 for y_d') bounding g''; where
        that can pass the bound the interval is sampled 16 times finer, down to 1e-9 s. An
        interval still undecided there counts as reaching the bound."""
        n = self.n
        dt = CHECK_DT if dt is None else float(dt)
        arrays = (self.a, self.w, self.p, self.offset, q_center, b1, b2)
        if not all(np.isfinite(np.asarray(x, float)).all() for x in arrays):
            return sampled_check(self, t_end, q_center, b1, b2, dt)  # says where, once
        q_center = np.broadcast_to(np.asarray(q_center, float), (n,))
        b1 = np.broadcast_to(np.asarray(b1, float), (n,))
        b2 = np.broadcast_to(np.asarray(b2, float), (n,))
        period = self.period()
        horizon = min(float(t_end), period) if period is not None else float(t_end)
        absa, absw = np.abs(self.a), np.abs(self.w)
        A, tA, Y, tY = np.zeros(n), np.full(n, np.nan), np.zeros(n), np.full(n, np.nan)
        for j in range(n):
            for d, bound, out, at in ((0, b1[j], A, tA), (1, b2[j], Y, tY)):
                centre = q_center[j] if d == 0 else 0.0
                upper = (abs(self.offset[j] - centre) if d == 0 else 0.0) + (absa[j] * absw[j] ** d).sum()
                if upper <= bound:
                    out[j] = upper  # proven; not a problem
                    continue
                curv = (absa[j] * absw[j] ** (d + 2)).sum()
                out[j], at[j] = self._worst(j, d, centre, bound, curv, horizon, dt)
        return box_problems(self.check_key, n, A, tA, Y, tY, b1, b2)

    def _worst(self, j: int, d: int, centre: float, bound: float, curv: float, horizon: float,
               dt: float) -> tuple[float, float]:
        """(value, t) of the largest sample of abs(g), g = y_d,j^(d) - centre, over [0, horizon],
        or, when no sample passes ``bound`` but an excursion between samples might, of the
        refined samples (see :meth:`check`); a value <= bound means none passes it."""
        tol = 1e-12 * max(1.0, abs(bound))
        steps = int(np.floor(horizon / dt + 1e-9)) + 1
        worst, at = -np.inf, np.nan
        doubt: list[np.ndarray] = []
        for k0 in range(0, steps, 65536):
            t = (k0 + np.arange(min(65536, steps - k0))) * dt
            if k0 + len(t) == steps and t[-1] < horizon:
                t = np.append(t, horizon)
            g = np.abs(self._derivative(t, d, j) - centre)
            i = int(np.argmax(g))
            if g[i] > worst:
                worst, at = float(g[i]), float(t[i])
            if worst <= bound:
                slope = np.abs(self._derivative(t, d + 1, j))
                maybe = g + slope * dt / 2 + curv * dt * dt / 8 > bound + tol
                doubt.append(t[maybe])
        if worst > bound:
            return worst, at
        step = dt
        centres = np.concatenate(doubt) if doubt else np.zeros(0)
        while centres.size:
            if step < 1e-9:
                return float(np.nextafter(bound + tol, np.inf)), float(centres[0])  # undecided: counted as passing
            fine = step / 16
            t = (centres[:, None] + (np.arange(-8, 9) * fine)[None, :]).ravel()
            t = np.unique(t[(t >= 0) & (t <= horizon)])
            g = np.abs(self._derivative(t, d, j) - centre)
            i = int(np.argmax(g))
            if g[i] > bound:
                return float(g[i]), float(t[i])
            slope = np.abs(self._derivative(t, d + 1, j))
            maybe = g + slope * fine / 2 + curv * fine * fine / 8 > bound + tol
            centres, step = t[maybe], fine
        return worst, at


class MultisineRefCfg(StrictModel):
    kind: Literal["multisine"]
    offset: PerJoint = 0.0  # rad
    amplitudes: list[float] | list[list[float]]  # rad: n rows of m terms, or one row for every joint
    frequencies: list[float] | list[list[float]]  # rad/s, the same shape
    phases: list[float] | list[list[float]] = []  # rad, the same shape; [] (default): all 0


def _terms(value, n: int, m_expected: int | None, key: str) -> np.ndarray:
    from blf_mujoco.errors import ConfigValueError

    rows = [list(r) if isinstance(r, list) else None for r in value]
    if value and all(r is None for r in rows):  # a flat list: one row for every joint
        rows = [list(value)]
    if not rows or any(r is None for r in rows):
        raise ConfigValueError(key, "expected a list of m terms, or n lists of m terms (one per joint)")
    if not rows or any(len(r) == 0 for r in rows):
        raise ConfigValueError(key, "expected n rows of m terms (or one row), none empty")
    if len({len(r) for r in rows}) > 1:
        raise ConfigValueError(key, f"rows of different lengths {sorted({len(r) for r in rows})}")
    if len(rows) == 1:
        rows = rows * n
    elif len(rows) != n:
        raise ConfigValueError(key, f"expected {n} rows (one per joint) or one row, got {len(rows)}")
    arr = np.array(rows, float)
    if m_expected is not None and arr.shape[1] != m_expected:
        raise ConfigValueError(key, f"expected {m_expected} terms per row (as amplitudes), got {arr.shape[1]}")
    return arr


@register_reference("multisine", MultisineRefCfg, "offset + sum of sinusoids per joint (amplitudes, frequencies, phases)")
def _build_multisine(p: MultisineRefCfg, ctx: ReferenceContext) -> Reference:
    n = ctx.n
    a = _terms(p.amplitudes, n, None, "reference.amplitudes")
    w = _terms(p.frequencies, n, a.shape[1], "reference.frequencies")
    ph = _terms(p.phases, n, a.shape[1], "reference.phases") if p.phases else np.zeros_like(a)
    return Multisine(p.offset, a, w, ph)

