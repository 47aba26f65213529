"""Reference trajectories y_d(t) with analytic first and second derivatives (Assumption 3), and
the registry of reference kinds.

A reference is evaluated in *blocks*: :meth:`Reference.fill` writes y_d, y_d' and y_d'' for the
control steps k0 .. k0 + B - 1 (t = k dt) into (B, n) arrays that the closed loop consumes row by
row (:mod:`blf_mujoco.loop`). So any reference kind, written in numpy or compiled, runs in the
compiled loop without the loop knowing its form, and the memory it needs is one block, whatever
the horizon. :meth:`Reference.sample` evaluates one instant (for a controller's reset, the
video's ghost arm, the feasibility check).

A kind is added by a parameter model (a :class:`~blf_mujoco.schema.StrictModel` with a ``kind``
literal; per-joint fields marked as in the scenario schema) and a builder, registered with
:func:`register_reference`; a scenario's ``[reference]`` table names it by ``kind``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from blf_mujoco import kernels, resources
from blf_mujoco.registry import Registry
from blf_mujoco.schema import PerJoint, StrictModel
from blf_mujoco.shipped import SCENARIOS_DIR


class RefSample:
    """y_d (rad), y_d' (rad/s), y_d'' (rad/s^2) at one instant, as length-n arrays."""

    __slots__ = ("yd", "yd_dot", "yd_ddot")

    def __init__(self, n: int):
        self.yd = np.zeros(n)
        self.yd_dot = np.zeros(n)
        self.yd_ddot = np.zeros(n)


class Reference(ABC):
    n: int

    @abstractmethod
    def fill(self, k0: int, dt: float, yd: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray) -> None:
        """Write y_d, y_d', y_d'' at t = (k0 + i) dt, i = 0 .. B - 1, into the (B, n) arrays.

        t is computed as ``(k0 + i) * dt`` (one product per row), the same instants at which the
        loop steps."""

    def sample(self, t: float, out: RefSample) -> RefSample:
        """Write y_d(t) and its derivatives into ``out`` (one instant; not on the hot path)."""
        blocks = [np.zeros((1, self.n)) for _ in range(3)]
        self._fill_times(np.array([float(t)]), *blocks)
        out.yd[:], out.yd_dot[:], out.yd_ddot[:] = blocks[0][0], blocks[1][0], blocks[2][0]
        return out

    def _fill_times(self, t: np.ndarray, yd, yd_dot, yd_ddot) -> None:
        """Evaluate at arbitrary instants ``t`` (s); kinds override this or :meth:`sample`."""
        raise NotImplementedError(f"{type(self).__name__} evaluates only through fill()")

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, Y): per-joint bounds on |y_d| and |y_d'| over all t (Assumption 3)."""

    def period(self) -> float | None:
        """The common period (s) of every moving joint, or None if there is none."""
        return None

    #: The key that :meth:`check`'s problems name (a kind's own, e.g. ``reference.q``).
    check_key = "reference"

    def extremes(self, t_end: float, q_center) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """``(A, tA, Y, tY)``: max abs(y_d - q_center) and max abs(y_d') per joint over [0, t_end]
        in closed form, with an instant (s) where each is reached (NaN where not stated); None
        where the kind has no closed form (then :meth:`check` samples)."""
        return None

    def check(self, t_end: float, q_center, b1, b2, dt: float | None = None) -> list[tuple[str, str]]:
        """Problems of y_d over [0, t_end]: ``(key, message)`` for each joint whose y_d leaves the
        position box abs(y_d - q_center) <= b1 or whose y_d' exceeds the velocity bound b2; [] if none.

        Exact (closed form, whatever the horizon or the length of a segment) for ``sinusoid``,
        ``setpoint``, ``waypoints`` (quintic: the extremes of y_d are waypoints or y_d(t_end), the
        peak of y_d' is 15/8 step / duration at mid-segment), ``table``, ruckig waypoints and
        ``cartesian`` (the extremes of each cubic of the spline, :func:`_cubic_extremes`), looped
        or not. ``multisine`` has no closed form: proven by the amplitude bounds where they fit
        (abs(offset - q_center) + sum abs(a), sum abs(a w)), else sampled every ``dt`` and refined
        between samples with a bound on the next derivative, so no excursion hides between
        samples (:meth:`Multisine.check`). A kind registered from outside that defines neither
        :meth:`extremes` nor its own check is sampled every ``dt`` (default :data:`CHECK_DT`, 1 ms)."""
        ext = None
        if all(np.isfinite(np.asarray(x, float)).all() for x in (q_center, b1, b2)):
            with np.errstate(all="ignore"):
                ext = self.extremes(t_end, q_center)
        if ext is None or not (np.isfinite(ext[0]).all() and np.isfinite(ext[2]).all()):
            # no closed form, or non-finite values: the samples say where
            return _reference_check(self, t_end, q_center, b1, b2, CHECK_DT if dt is None else dt)
        return _box_problems(self.check_key, self.n, *ext, b1, b2)

    def peak_acceleration(self, t_end: float, dt: float | None = None) -> np.ndarray:
        """max abs(y_d'') per joint (rad/s^2) over [0, t_end], sampled every ``dt`` (for reporting)."""
        return _reference_peak_acceleration(self, t_end, CHECK_DT if dt is None else dt)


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


# ------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ReferenceEntry:
    kind: str
    params: type[StrictModel]
    build: Callable[[StrictModel, int], Reference]
    description: str
    #: string parameters that name files: a relative one is resolved against the scenario file's
    #: folder when the scenario is loaded (an override given by --set, against the current folder)
    path_fields: tuple[str, ...] = ()


#: The reference kinds (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.references``).
REFERENCES: Registry[ReferenceEntry] = Registry(
    "references", "reference", group="blf_mujoco.references", built=("blf_mujoco.reference", "Reference"))


def register_reference(kind: str, params: type[StrictModel], description: str, path_fields: tuple[str, ...] = ()):
    """Decorator: register ``build(params, n) -> Reference`` under ``kind`` (``params`` has its
    per-joint fields broadcast to length n before the builder sees them)."""

    def deco(build):
        REFERENCES.add(ReferenceEntry(kind, params, build, description, tuple(path_fields)))
        return build

    return deco


def reference_kinds() -> list[str]:
    return REFERENCES.kinds()


def get_reference(kind: str) -> ReferenceEntry:
    return REFERENCES.get(kind)


def build_reference(params: StrictModel, n: int) -> Reference:
    """The reference of a resolved scenario's ``[reference]`` table (a builder that returns no
    Reference is a ConfigValueError on reference.kind)."""
    return REFERENCES.check_built(params.kind, get_reference(params.kind).build(params, n), "reference.kind")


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
def _build_sinusoid(p: SinusoidRefCfg, n: int) -> Reference:
    return Sinusoid(p.amplitude, p.omega, p.phase, p.offset)


@register_reference("setpoint", SetpointRefCfg, "constant y_d = value")
def _build_setpoint(p: SetpointRefCfg, n: int) -> Reference:
    return Setpoint(p.value)


# ----------------------------------------------------------------- checks against the box (all kinds)
#: Sampling step (s) of :meth:`Reference.check` and :meth:`Reference.peak_acceleration`.
CHECK_DT = 1e-3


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


def _box_problems(key: str, n: int, A, tA, Y, tY, b1, b2) -> list[tuple[str, str]]:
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


def _check_dense(ref: Reference, t_end: float, dt: float):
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


def _reference_check(self: Reference, t_end: float, q_center, b1, b2, dt: float) -> list[tuple[str, str]]:
    """:meth:`Reference.check`."""
    with np.errstate(all="ignore"):  # non-finite samples are reported as a problem, not warned about
        return _reference_check_samples(self, t_end, q_center, b1, b2, dt)


def _reference_check_samples(self: Reference, t_end: float, q_center, b1, b2, dt: float) -> list[tuple[str, str]]:
    n = self.n
    q_center = np.broadcast_to(np.asarray(q_center, float), (n,))
    b1 = np.broadcast_to(np.asarray(b1, float), (n,))
    b2 = np.broadcast_to(np.asarray(b2, float), (n,))
    worst_q, worst_v = np.full(n, -np.inf), np.full(n, -np.inf)
    at_q, at_v = np.zeros(n), np.zeros(n)
    for t, yd, yd_dot, yd_ddot in _check_dense(self, t_end, dt):
        bad = ~(np.isfinite(yd) & np.isfinite(yd_dot) & np.isfinite(yd_ddot))
        if bad.any():  # e.g. a degenerate table: NaN would pass every comparison below
            r, j = np.argwhere(bad)[0]
            return [(self.check_key, f"y_d[{j}] or its derivatives are not finite at t = {t[r]:.4g} s")]
        dq = np.abs(yd - q_center)
        dv = np.abs(yd_dot)
        for arr, worst, at in ((dq, worst_q, at_q), (dv, worst_v, at_v)):
            i = np.argmax(arr, axis=0)
            m = arr[i, np.arange(n)]
            better = m > worst
            worst[better], at[better] = m[better], t[i][better]
    return _box_problems(self.check_key, n, worst_q, at_q, worst_v, at_v, b1, b2)


def _reference_peak_acceleration(self: Reference, t_end: float, dt: float) -> np.ndarray:
    """:meth:`Reference.peak_acceleration`."""
    peak = np.zeros(self.n)
    for _, _, _, yd_ddot in _check_dense(self, t_end, dt):
        peak = np.maximum(peak, np.abs(yd_ddot).max(axis=0))
    return peak


def _times(k0: int, dt: float, rows: int) -> np.ndarray:
    """t = (k0 + i) dt, i = 0 .. rows - 1: the loop's instants, one product per row."""
    return (k0 + np.arange(rows)) * dt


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
        self._fill_times(_times(k0, dt, yd.shape[0]), yd, yd_dot, yd_ddot)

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
            return _reference_check(self, t_end, q_center, b1, b2, dt)  # says where, once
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
        return _box_problems(self.check_key, n, A, tA, Y, tY, b1, b2)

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


# ------------------------------------------------------------------------------------- waypoints
#: Minimum-jerk blend p(s) = 10 s^3 - 15 s^4 + 6 s^5 on s in [0, 1]: max p' = 15/8 (s = 1/2),
#: max abs(p'') = 10 / sqrt(3) (s = 1/2 -+ sqrt(3)/6).
_PEAK_P1 = 15.0 / 8.0
_PEAK_P2 = 10.0 / np.sqrt(3.0)


class Waypoints(Reference):
    """Joint waypoints q_k at times t_k (t_0 = 0, increasing), joined by quintic (minimum-jerk)
    segments that start and end at rest (zero y_d' and y_d'' at every waypoint); after the last
    time y_d holds the last point, or, with ``loop``, the cycle repeats (period t_{K-1})."""

    check_key = "reference.q"

    def __init__(self, q, t, loop: bool = False):
        self.q = np.asarray(q, dtype=float)  # (K, n) rad
        self.t = np.asarray(t, dtype=float)  # (K,) s
        self.loop = bool(loop)
        self.n = self.q.shape[1]
        self.cycle = float(self.t[-1])
        self._h = np.diff(self.t)  # (K - 1,)
        self._dq = np.diff(self.q, axis=0)  # (K - 1, n)

    def _fill_times(self, t, yd, yd_dot, yd_ddot) -> None:
        t = np.asarray(t, float)
        if self.loop:
            t = np.mod(t, self.cycle)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self._h) - 1)
        h = self._h[k][:, None]
        s = np.clip((t - self.t[k])[:, None] / h, 0.0, 1.0)
        s2 = s * s
        p0 = s2 * s * (10.0 + s * (-15.0 + 6.0 * s))
        p1 = s2 * (30.0 + s * (-60.0 + 30.0 * s)) / h
        p2 = s * (60.0 + s * (-180.0 + 120.0 * s)) / (h * h)
        dq = self._dq[k]
        yd[:] = self.q[k] + dq * p0
        yd_dot[:] = dq * p1
        yd_ddot[:] = dq * p2

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        self._fill_times(_times(k0, dt, yd.shape[0]), yd, yd_dot, yd_ddot)

    def bounds(self):
        # Each segment is monotone between its two points: the extremes of y_d are waypoints.
        return np.abs(self.q).max(axis=0), (np.abs(self._dq) * _PEAK_P1 / self._h[:, None]).max(axis=0)

    def extremes(self, t_end: float, q_center):
        """Exact, per segment: each quintic is monotone between its two points, so the extremes of
        y_d are waypoints or y_d(t_end) (a segment cut by the horizon), and abs(y_d') peaks at
        15/8 step / duration at mid-segment (30 s^2 (1 - s)^2 rises on s in [0, 1/2]). Every
        segment counts, however short; a loop covers all of them once t_end >= its period."""
        q_center = np.broadcast_to(np.asarray(q_center, float), (self.n,))
        starts = self.t[:-1]
        whole = self.loop and t_end >= self.cycle
        used = np.flatnonzero(np.ones(len(starts), bool) if whole else starts < t_end)
        h = self._h[used]
        s_end = np.ones(len(used)) if whole else np.minimum(1.0, (t_end - starts[used]) / h)
        s_end = s_end[:, None]
        # position: the segments' first points and where each used segment ends
        ends = self.q[used] + self._dq[used] * (s_end ** 3 * (10.0 + s_end * (-15.0 + 6.0 * s_end)))
        cand = np.concatenate([np.abs(self.q[used] - q_center), np.abs(ends - q_center)])
        times = np.concatenate([starts[used], starts[used] + s_end[:, 0] * h])
        i = np.argmax(cand, axis=0)
        A, tA = cand[i, np.arange(self.n)], times[i]
        # velocity: 30 s^2 (1 - s)^2 / h at s = min(s_end, 1/2)
        s_pk = np.minimum(s_end, 0.5)
        v = np.abs(self._dq[used]) * (30.0 * s_pk ** 2 * (1.0 - s_pk) ** 2) / h[:, None]
        k = np.argmax(v, axis=0)
        Y, tY = v[k, np.arange(self.n)], starts[used][k] + s_pk[k, 0] * h[k]
        return A, tA, Y, tY

    def peak_acceleration(self, t_end: float, dt: float | None = None) -> np.ndarray:
        """max abs(y_d'') per joint over [0, t_end], exact (the segments that start before t_end)."""
        starts = self.t[:-1]
        used = np.ones(len(starts), bool) if self.loop and t_end >= self.cycle else starts < t_end
        acc = np.abs(self._dq[used]) * _PEAK_P2 / self._h[used, None] ** 2
        return acc.max(axis=0) if acc.size else np.zeros(self.n)

    def period(self):
        return self.cycle if self.loop else None


# ------------------------------------------------------------------------------------- table
def cubic_spline(t: np.ndarray, y: np.ndarray, boundary: str = "clamped") -> np.ndarray:
    """Coefficients (4, K - 1, n) of the C2 cubic spline through (t_k, y_k): on [t_k, t_k+1],
    y = c0 + c1 x + c2 x^2 + c3 x^3 with x = t - t_k. ``boundary``: ``"clamped"`` (y' = 0 at
    both ends) or ``"natural"`` (y'' = 0 at both ends). Solved for the second derivatives
    M_k by the Thomas algorithm (numpy; no scipy)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    K = len(t)
    h = np.diff(t)
    slope = np.diff(y, axis=0) / h[:, None]
    # Tridiagonal system sub_k M_{k-1} + diag_k M_k + sup_k M_{k+1} = rhs_k, k = 0 .. K-1.
    sub, diag, sup = np.zeros(K), np.ones(K), np.zeros(K)
    rhs = np.zeros_like(y)
    sub[1:-1], diag[1:-1], sup[1:-1] = h[:-1], 2 * (h[:-1] + h[1:]), h[1:]
    rhs[1:-1] = 6 * (slope[1:] - slope[:-1])
    if boundary == "clamped":  # y'(t_0) = y'(t_K-1) = 0
        diag[0], sup[0], rhs[0] = 2 * h[0], h[0], 6 * slope[0]
        sub[-1], diag[-1], rhs[-1] = h[-1], 2 * h[-1], -6 * slope[-1]
    elif boundary != "natural":
        raise ValueError(f"unknown boundary {boundary!r}")
    # Forward sweep, back substitution.
    c, d = np.zeros(K), np.zeros_like(y)
    c[0], d[0] = sup[0] / diag[0], rhs[0] / diag[0]
    for k in range(1, K):
        m = diag[k] - sub[k] * c[k - 1]
        c[k] = sup[k] / m
        d[k] = (rhs[k] - sub[k] * d[k - 1]) / m
    M = np.zeros_like(y)
    M[-1] = d[-1]
    for k in range(K - 2, -1, -1):
        M[k] = d[k] - c[k] * M[k + 1]
    hh = h[:, None]
    return np.stack([y[:-1], slope - hh * (2 * M[:-1] + M[1:]) / 6, M[:-1] / 2, (M[1:] - M[:-1]) / (6 * hh)])


def _cubic_points(c0, c1, c2, c3, h) -> tuple[np.ndarray, np.ndarray]:
    """(X, V): the points x in [0, h] where c0 + c1 x + c2 x^2 + c3 x^3 can have its extremes
    (both ends and the real roots of the derivative inside), stacked on a first axis of 4, and
    the values there; a candidate that does not exist repeats x = 0."""
    c0, c1, c2, c3, h = np.broadcast_arrays(*(np.asarray(x, float) for x in (c0, c1, c2, c3, h)))
    a, b, c = 3 * c3, 2 * c2, c1  # derivative a x^2 + b x + c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        qq = -0.5 * (b + np.copysign(sq, b))  # roots qq / a and c / qq, without cancellation
        quad = a != 0
        r1 = np.where(quad, qq / a, -c / b)
        r2 = np.where(quad, c / qq, -c / b)
    xs = [np.zeros_like(h), h]
    for r in (r1, r2):
        ok = np.isfinite(r) & (r > 0) & (r < h) & (disc >= 0)
        xs.append(np.where(ok, r, 0.0))
    X = np.stack(xs)
    return X, c0 + X * (c1 + X * (c2 + X * c3))


def _cubic_extremes(c0, c1, c2, c3, h):
    """max abs of c0 + c1 x + c2 x^2 + c3 x^3 on x in [0, h], per segment and joint (exact: the
    ends and the real roots of the derivative inside)."""
    return np.abs(_cubic_points(c0, c1, c2, c3, h)[1]).max(axis=0)


def _cubic_max_abs(c0, c1, c2, c3, h) -> tuple[np.ndarray, np.ndarray]:
    """max abs of the cubics (segments on the first axis, joints on the second) over all segments
    per joint, and the segment and x where it is reached: (value (n,), segment (n,), x (n,))."""
    X, V = _cubic_points(c0, c1, c2, c3, h)
    V = np.abs(V).reshape(-1, V.shape[-1])  # (4 S, n)
    X = X.reshape(-1, X.shape[-1])
    i = np.argmax(V, axis=0)
    cols = np.arange(V.shape[-1])
    return V[i, cols], i % c0.shape[0], X[i, cols]


def cubic_range(c0, c1, c2, c3, h) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lo, x_lo, hi, x_hi): min and max of each cubic c0 + c1 x + c2 x^2 + c3 x^3 on [0, h] (exact)
    and where they are reached, per segment and joint."""
    X, V = _cubic_points(c0, c1, c2, c3, h)
    i, k = np.argmin(V, axis=0), np.argmax(V, axis=0)
    take = lambda A, j: np.take_along_axis(A, j[None], axis=0)[0]  # noqa: E731
    return take(V, i), take(X, i), take(V, k), take(X, k)


class Table(Reference):
    """A trajectory given at times t_k (s, first 0, increasing) by joint values q_k, interpolated
    by a C2 cubic spline (clamped: at rest at both ends, or natural); after the last time y_d
    holds the last value with y_d' = y_d'' = 0: with ``clamped`` only y_d'' jumps there, with
    ``natural`` y_d' too (use it only where the horizon ends by the last time)."""

    check_key = "reference.file"

    def __init__(self, t, q, boundary: str = "clamped"):
        self.t = np.asarray(t, float)
        self.q = np.asarray(q, float)
        self.n = self.q.shape[1]
        self.boundary = boundary
        self.coef = cubic_spline(self.t, self.q, boundary)  # (4, K - 1, n)
        self._h = np.diff(self.t)
        self._end = self.q[-1].copy()  # y_d after the last time: the last value, at rest

    def _fill_times(self, t, yd, yd_dot, yd_ddot) -> None:
        t = np.asarray(t, float)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self._h) - 1)
        after = t >= self.t[-1]
        x = (np.minimum(t, self.t[-1]) - self.t[k])[:, None]
        c0, c1, c2, c3 = self.coef[0][k], self.coef[1][k], self.coef[2][k], self.coef[3][k]
        yd[:] = c0 + x * (c1 + x * (c2 + x * c3))
        yd_dot[:] = c1 + x * (2 * c2 + x * (3 * c3))
        yd_ddot[:] = 2 * c2 + x * (6 * c3)
        if after.any():
            yd[after] = self._end
            yd_dot[after] = 0.0
            yd_ddot[after] = 0.0

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        self._fill_times(_times(k0, dt, yd.shape[0]), yd, yd_dot, yd_ddot)

    def bounds(self):
        c0, c1, c2, c3 = self.coef
        h = self._h[:, None]
        A = _cubic_extremes(c0, c1, c2, c3, h).max(axis=0)
        Y = _cubic_extremes(c1, 2 * c2, 3 * c3, np.zeros_like(c3), h).max(axis=0)
        return np.maximum(A, np.abs(self._end)), Y

    def _segments(self, t_end: float) -> tuple[np.ndarray, np.ndarray]:
        """The segments y_d runs through over [0, t_end] and the part of each it covers (s)."""
        starts = self.t[:-1]
        horizon = min(float(t_end), self.cycle) if getattr(self, "loop", False) else float(t_end)
        used = np.flatnonzero(starts < horizon)
        return used, np.minimum(self._h[used], horizon - starts[used])

    def extremes(self, t_end: float, q_center):
        """Exact: the extremes of each cubic (and of its derivative) over the part of its segment
        inside [0, t_end], every segment however short (the held end value is the last knot)."""
        q_center = np.broadcast_to(np.asarray(q_center, float), (self.n,))
        used, h = self._segments(t_end)
        c0, c1, c2, c3 = (c[used] for c in self.coef)
        h = h[:, None]
        A, kA, xA = _cubic_max_abs(c0 - q_center, c1, c2, c3, h)
        Y, kY, xY = _cubic_max_abs(c1, 2 * c2, 3 * c3, np.zeros_like(c3), h)
        return A, self.t[used][kA] + xA, Y, self.t[used][kY] + xY

    def peak_acceleration(self, t_end: float, dt: float | None = None) -> np.ndarray:
        """max abs(y_d'') per joint over [0, t_end], exact (y_d'' is linear on each segment)."""
        used, h = self._segments(t_end)
        c2, c3 = self.coef[2][used], self.coef[3][used]
        acc = np.maximum(np.abs(2 * c2), np.abs(2 * c2 + 6 * c3 * h[:, None]))
        return acc.max(axis=0) if acc.size else np.zeros(self.n)

    def period(self):
        return None


def load_table(file: str, n: int, key: str = "reference.file") -> tuple[np.ndarray, np.ndarray]:
    """(t, q) of a CSV (columns t, q_1 .. q_n; '#' comments and one header row allowed) or an NPZ
    (arrays ``t`` and ``q``) file; ``file`` is absolute, relative to the current directory or,
    failing that, to the shipped scenarios folder. Problems raise ConfigValueError naming ``key``."""
    from pathlib import Path

    from blf_mujoco.errors import ConfigValueError

    path = Path(file).expanduser()
    if not path.is_absolute() and not path.is_file():
        shipped = SCENARIOS_DIR / path
        if shipped.is_file():
            path = shipped
    if not path.is_file():
        raise ConfigValueError(key, f"no such file: {file!r}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            t, q = _read_npz(path, file, key)
        elif suffix in (".csv", ".txt"):
            size = path.stat().st_size  # parsed into Python floats: 11 x the text, measured on a 14 MB CSV
            resources.check_bytes(key, CSV_BYTES_PER_BYTE * size, f"{file!r} ({resources.human(size)} of text)")
            text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (as spreadsheets write) is not data
            lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
            if lines and not _is_numeric_row(lines[0]):
                lines = lines[1:]  # a header row
            if not lines:
                raise ConfigValueError(key, f"{file!r}: no data rows (expected rows t, q_1 .. q_n)")
            rows = [[float(x) for x in ln.split(",")] for ln in lines]
            width = {len(r) for r in rows}
            if len(width) > 1:
                raise ConfigValueError(key, f"{file!r}: rows of different lengths {sorted(width)}")
            data = np.array(rows, float).reshape(len(rows), -1)
            t, q = data[:, 0], data[:, 1:]
        else:
            raise ConfigValueError(key, f"{file!r}: expected a .csv or .npz file")
    except ConfigValueError:
        raise
    except UnicodeDecodeError as exc:
        raise ConfigValueError(key, f"cannot read {file!r}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x})") from None
    except (ValueError, OSError) as exc:
        raise ConfigValueError(key, f"cannot read {file!r}: {exc}") from None
    if q.ndim == 1:
        q = q[:, None]
    if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise ConfigValueError(key, f"{file!r}: t must be one column and q one row per t "
                                    f"(got t {t.shape}, q {q.shape})")
    if q.shape[1] != n:
        raise ConfigValueError(key, f"{file!r}: expected {n} q columns (one per joint) after t, got {q.shape[1]}")
    if t.shape[0] < 2:
        raise ConfigValueError(key, f"{file!r}: needs at least 2 rows, got {t.shape[0]}")
    if not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise ConfigValueError(key, f"{file!r}: contains NaN or infinite values")
    if t[0] != 0.0:
        raise ConfigValueError(key, f"{file!r}: the first time must be 0, got {float(t[0])!r}")
    if not (np.diff(t) > 0).all():
        i = int(np.argmin(np.diff(t) > 0)) + 1
        raise ConfigValueError(key, f"{file!r}: times must increase (row {i}: t = {float(t[i])!r} after {float(t[i - 1])!r})")
    check_spline_bytes(key, len(t), n, f"a spline through the {len(t)} rows of {file!r}")
    return t, q


#: Bytes of memory per byte of a CSV table while it is parsed (the text, its lines, Python floats):
#: 11 measured on a 14 MB CSV of 500 000 rows of 3 numbers; 16 with a margin.
CSV_BYTES_PER_BYTE = 16


def spline_bytes(knots: int, n: int) -> int:
    """Bytes of a :class:`Table` of ``knots`` rows of n joints: t, q, the (4, K - 1, n) coefficients
    and the tridiagonal solve's arrays (16 entries per knot and joint, with a margin)."""
    return resources.WORD * knots * 16 * (n + 1)


def check_spline_bytes(key: str, knots: int, n: int, what: str) -> None:
    """:func:`blf_mujoco.resources.check_bytes` for a spline of ``knots`` knots, before it is built."""
    resources.check_bytes(key, spline_bytes(knots, n), what)


def _read_npz(path, file: str, key: str) -> tuple[np.ndarray, np.ndarray]:
    """Arrays ``t`` and ``q`` of an NPZ archive (a zip of .npy arrays), as real floats; anything
    else (not a zip, a single .npy renamed, a damaged archive, pickled objects, complex or non-numeric
    arrays) is one ConfigValueError naming ``key``. The arrays' size is checked against the memory
    before they are read."""
    import zipfile

    from blf_mujoco.errors import ConfigValueError

    with open(path, "rb") as fh:
        magic = fh.read(6)
    if magic == b"\x93NUMPY":
        raise ConfigValueError(key, f"{file!r} is a single .npy array, not an .npz archive (expected arrays 't' and 'q': "
                                    f"numpy.savez(file, t=t, q=q))")
    if not zipfile.is_zipfile(path):
        raise ConfigValueError(key, f"{file!r} is not an .npz archive (a zip of .npy arrays 't' and 'q')")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [a for a in ("t", "q") if a not in z.files]
            if missing:
                raise ConfigValueError(key, f"{file!r} has no array {missing[0]!r} (expected arrays 't' and 'q')")
            size = sum(i.file_size for i in z.zip.infolist()  # uncompressed bytes
                       if i.filename in ("t", "q", "t.npy", "q.npy"))
            resources.check_bytes(key, 2 * size, f"{file!r} ({resources.human(size)} of arrays)")
            arrays = {"t": z["t"], "q": z["q"]}
    except ConfigValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile, numpy's format reader: whatever a damaged file raises
        raise ConfigValueError(key, f"cannot read {file!r}: {type(exc).__name__}: {exc}") from None
    for name, a in arrays.items():
        if np.iscomplexobj(a):
            raise ConfigValueError(key, f"{file!r}: array {name!r} is complex ({a.dtype}): t and q must be real numbers")
        if a.dtype.kind not in "biuf":
            raise ConfigValueError(key, f"{file!r}: array {name!r} holds {a.dtype} values, not numbers")
    return np.asarray(arrays["t"], float), np.asarray(arrays["q"], float)


def _is_numeric_row(line: str) -> bool:
    try:
        [float(x) for x in line.split(",")]
    except ValueError:
        return False
    return True


# ------------------------------------------------------------------------------------- registry
class MultisineRefCfg(StrictModel):
    kind: Literal["multisine"]
    offset: PerJoint = 0.0  # rad
    amplitudes: list[float] | list[list[float]]  # rad: n rows of m terms, or one row for every joint
    frequencies: list[float] | list[list[float]]  # rad/s, the same shape
    phases: list[float] | list[list[float]] = []  # rad, the same shape; [] (default): all 0


class WaypointsRefCfg(StrictModel):
    kind: Literal["waypoints"]
    q: list[float | list[float]]  # rad: K points, each n values (or one value for every joint)
    t: list[float] | None = None  # s: K times, the first 0, increasing (quintic timing)
    loop: bool = False  # repeat the cycle (the last point must equal the first)
    #: "quintic": minimum-jerk segments at the given times; "ruckig": time-optimal state-to-state
    #: segments (at rest at each waypoint) under the limits below, the times computed
    timing: Literal["quintic", "ruckig"] = "quintic"
    max_velocity: PerJoint | None = None  # rad/s (ruckig)
    max_acceleration: PerJoint | None = None  # rad/s^2 (ruckig)
    max_jerk: PerJoint | None = None  # rad/s^3 (ruckig)
    dwell: float = 0.0  # s at rest at each waypoint (ruckig)


class TableRefCfg(StrictModel):
    kind: Literal["table"]
    file: str  # CSV (t, q_1 .. q_n) or NPZ (t, q)
    boundary: Literal["clamped", "natural"] = "clamped"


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
def _build_multisine(p: MultisineRefCfg, n: int) -> Reference:
    a = _terms(p.amplitudes, n, None, "reference.amplitudes")
    w = _terms(p.frequencies, n, a.shape[1], "reference.frequencies")
    ph = _terms(p.phases, n, a.shape[1], "reference.phases") if p.phases else np.zeros_like(a)
    return Multisine(p.offset, a, w, ph)


@register_reference("waypoints", WaypointsRefCfg, "joint waypoints joined by minimum-jerk (quintic) segments, at rest at each")
def _build_waypoints(p: WaypointsRefCfg, n: int) -> Reference:
    from blf_mujoco.errors import ConfigValueError

    if len(p.q) < 2:
        raise ConfigValueError("reference.q", f"needs at least 2 waypoints, got {len(p.q)}")
    if p.timing == "ruckig":
        return _build_ruckig(p, n)
    for key in ("max_velocity", "max_acceleration", "max_jerk"):
        if getattr(p, key) is not None:
            raise ConfigValueError(f"reference.{key}", "is used only with timing = \"ruckig\"")
    if p.t is None:
        raise ConfigValueError("reference.t", "missing required key (the waypoints' times; or timing = \"ruckig\")")
    if len(p.t) != len(p.q):
        raise ConfigValueError("reference.t", f"expected {len(p.q)} times (one per waypoint), got {len(p.t)}")
    q = np.zeros((len(p.q), n))
    for k, point in enumerate(p.q):
        if isinstance(point, list):
            if len(point) != n:
                raise ConfigValueError(f"reference.q[{k}]", f"expected {n} values (one per joint) or a scalar, "
                                                            f"got {len(point)}")
            q[k] = point
        else:
            q[k] = float(point)
    t = np.array(p.t, float)
    if t[0] != 0.0:
        raise ConfigValueError("reference.t[0]", f"the first time must be 0, got {float(t[0])!r}")
    for k in range(1, len(t)):
        if not t[k] > t[k - 1]:
            raise ConfigValueError(f"reference.t[{k}]", f"times must increase: {float(t[k])!r} after {float(t[k - 1])!r}")
    if p.loop and not np.allclose(q[-1], q[0], rtol=0, atol=1e-12):
        raise ConfigValueError("reference.q", "with loop = true the last waypoint must equal the first")
    return Waypoints(q, t, p.loop)


@register_reference("table", TableRefCfg, "a CSV/NPZ table of t, q interpolated by a C2 cubic spline",
                    path_fields=("file",))
def _build_table(p: TableRefCfg, n: int) -> Reference:
    t, q = load_table(p.file, n)
    with np.errstate(all="ignore"):  # a degenerate table gives non-finite values: check() says so, once
        return Table(t, q, p.boundary)


class LoopedTable(Table):
    """A :class:`Table` repeated with its own duration as period (``loop``), or held at its end."""

    check_key = "reference.q"  # the ruckig waypoints

    def __init__(self, t, q, loop: bool):
        super().__init__(t, q, "clamped")
        self.loop = bool(loop)
        self.cycle = float(self.t[-1])

    def _fill_times(self, t, yd, yd_dot, yd_ddot) -> None:
        t = np.asarray(t, float)
        super()._fill_times(np.mod(t, self.cycle) if self.loop else t, yd, yd_dot, yd_ddot)

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        self._fill_times((k0 + np.arange(len(yd))) * dt, yd, yd_dot, yd_ddot)

    def period(self):
        return self.cycle if self.loop else None


#: Knot spacing of the spline through a ruckig trajectory (s).
RUCKIG_SAMPLE_DT = 0.002
#: Bytes of one ruckig sample held while sampling, besides its n positions (a time and an array object).
RUCKIG_SAMPLE_BYTES = 160


def _build_ruckig(p: WaypointsRefCfg, n: int) -> Reference:
    """Time-optimal, jerk-limited state-to-state segments (ruckig), at rest at each waypoint, sampled
    every RUCKIG_SAMPLE_DT and joined by a clamped C2 spline (consistent y_d', y_d'')."""
    from blf_mujoco.errors import ConfigValueError

    try:
        import ruckig
    except ImportError:
        raise ConfigValueError("reference.timing", "\"ruckig\" needs the ruckig package (pip install ruckig)") from None
    if p.t is not None:
        raise ConfigValueError("reference.t", "is computed with timing = \"ruckig\": leave it out (dwell sets rests)")
    limits = {}
    for key in ("max_velocity", "max_acceleration", "max_jerk"):
        v = getattr(p, key)
        if v is None:
            raise ConfigValueError(f"reference.{key}", "missing required key with timing = \"ruckig\"")
        v = np.broadcast_to(np.asarray(v, float), (n,)) if not isinstance(v, list) or len(v) == n else None
        if v is None or not (v > 0).all():
            raise ConfigValueError(f"reference.{key}", f"expected {n} positive values (one per joint) or one")
        limits[key] = [float(x) for x in v]
    if p.dwell < 0:
        raise ConfigValueError("reference.dwell", "must be >= 0")
    q = np.zeros((len(p.q), n))
    for k, point in enumerate(p.q):
        if isinstance(point, list) and len(point) != n:
            raise ConfigValueError(f"reference.q[{k}]", f"expected {n} values (one per joint) or a scalar")
        q[k] = point if isinstance(point, list) else float(point)
    if p.loop and not np.allclose(q[-1], q[0], rtol=0, atol=1e-12):
        raise ConfigValueError("reference.q", "with loop = true the last waypoint must equal the first")
    times, samples = [0.0], [q[0].copy()]
    t0 = 0.0
    otg = ruckig.Ruckig(n)
    for k in range(1, len(q)):
        inp = ruckig.InputParameter(n)
        inp.current_position, inp.target_position = q[k - 1].tolist(), q[k].tolist()
        inp.current_velocity = inp.current_acceleration = [0.0] * n
        inp.target_velocity = inp.target_acceleration = [0.0] * n
        inp.max_velocity, inp.max_acceleration = limits["max_velocity"], limits["max_acceleration"]
        inp.max_jerk = limits["max_jerk"]
        traj = ruckig.Trajectory(n)
        result = otg.calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise ConfigValueError(f"reference.q[{k}]", f"ruckig found no trajectory to this waypoint ({result})")
        duration = float(traj.duration)
        steps = max(2, int(np.ceil(duration / RUCKIG_SAMPLE_DT)))
        knots = len(times) + steps + (1 if p.dwell > 0 else 0)  # so far, with this segment's
        resources.check_bytes(f"reference.q[{k}]", knots * (RUCKIG_SAMPLE_BYTES + resources.WORD * n) + spline_bytes(knots, n),
                              f"the ruckig trajectory up to this waypoint ({t0 + duration:.4g} s, {knots} samples "
                              f"every {RUCKIG_SAMPLE_DT * 1e3:g} ms)")
        for s in np.linspace(0.0, duration, steps + 1)[1:]:
            pos, _, _ = traj.at_time(float(s))
            times.append(t0 + float(s))
            samples.append(np.asarray(pos, float))
        t0 += duration
        if p.dwell > 0:  # at rest at the waypoint
            times.append(t0 + p.dwell)
            samples.append(q[k].copy())
            t0 += p.dwell
    return LoopedTable(np.array(times), np.array(samples), p.loop)

