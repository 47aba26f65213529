"""The ``waypoints`` reference kind: joint waypoints joined by quintic minimum-jerk segments at
given times (state to state, at rest at each waypoint; bounds and extremes exact per segment), or,
with ``timing = "ruckig"``, by time-optimal jerk-limited segments computed offline by ruckig,
sampled every :data:`RUCKIG_SAMPLE_DT` and joined by the clamped spline of the ``table`` kind
(:class:`LoopedTable`)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from blf_mujoco import resources
from blf_mujoco.references.base import Reference, ReferenceContext, block_times, register_reference
from blf_mujoco.references.table import Table, spline_bytes
from blf_mujoco.schema import PerJoint, StrictModel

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
        self._fill_times(block_times(k0, dt, yd.shape[0]), yd, yd_dot, yd_ddot)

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


@register_reference("waypoints", WaypointsRefCfg, "joint waypoints joined by minimum-jerk (quintic) segments, at rest at each")
def _build_waypoints(p: WaypointsRefCfg, ctx: ReferenceContext) -> Reference:
    from blf_mujoco.errors import ConfigValueError

    n = ctx.n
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


# ------------------------------------------------------------------------------------- ruckig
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

