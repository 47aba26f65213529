"""The ``cartesian`` reference kind: an end-effector path in the world frame (waypoints or a
circle) turned into a joint reference *before* the run by inverse kinematics on the scenario's own
model (:attr:`ReferenceContext.model <blf_mujoco.references.ReferenceContext.model>`: the nominal
compile the controller gets; the scenario names its model once, in ``[model]``).

The path p(t) (m) of a named site or body is sampled every ``sample_dt`` (default 10 ms); at each
instant the joint configuration is solved by mink (differential IK, a QP per iteration with the
joint range as a limit) warm-started from the previous instant's solution, the first from the
scenario's ``initial.q`` (:attr:`ReferenceContext.q0`), so the path starts where the arm does. The
joint samples are joined by the C2 cubic spline of the ``table`` kind
(:class:`blf_mujoco.references.table.Table`, clamped: y_d' = 0 at both ends),
so y_d, y_d', y_d'' are consistent. The path starts and ends at rest (minimum-jerk waypoint
segments; the circle's phase speed ramps up and down smoothly over ``ramp`` seconds), so
y_d'(0) = 0.

A path point the IK cannot reach within ``tolerance`` (m), or only outside the joint range, is a
one-line :class:`~blf_mujoco.errors.ConfigValueError` naming ``reference.<field>``, the instant and
the point; so is a path that the IK instants could step over (a waypoint segment shorter than
``sample_dt``, a circle of fewer than 8 instants a turn). Between the instants the joint spline is
checked exactly (the extremes of its cubics) against the joint range and, as every reference, the
constraint box. Nothing here touches the network; the IK runs once, when the reference is built.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import mujoco
import numpy as np

from blf_mujoco import resources
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.references.base import ReferenceContext, register_reference
from blf_mujoco.references.table import Table, cubic_range, spline_bytes
from blf_mujoco.references.waypoints import Waypoints
from blf_mujoco.schema import StrictModel

__all__ = ["CartesianRefCfg", "CartesianPath", "solve_path", "circle_path", "waypoint_path"]


#: Most IK instants of one path: the IK takes 1.2 ms an instant (panda_circle: 951 instants in 1.19 s),
#: so this is about 2 min of IK, 1000 s of path at the default sample_dt.
MAX_IK_SAMPLES = 100_000


#: The one rule for the keys this kind no longer takes: the IK runs on the scenario's own model
#: from its own initial state (ReferenceContext), never on a model the reference names again.
_FROM_SCENARIO = "the cartesian reference takes the model and the IK's first seed from the scenario ([model], initial.q)"


class CartesianRefCfg(StrictModel):
    kind: Literal["cartesian"]
    #: keys of the old form (the IK's model and seed repeated here), each an error saying so
    retired_keys: ClassVar[dict[str, str]] = {key: f"{_FROM_SCENARIO}; remove reference.{key}"
                                              for key in ("model", "model_params", "q0")}
    frame: str  # the site or body whose origin follows the path
    frame_type: Literal["auto", "site", "body"] = "auto"  # auto: a site of that name, else a body
    orientation: Literal["hold", "free"] = "hold"  # hold: keep the frame's orientation at initial.q
    # waypoints: positions (m, world) at times (s, first 0, increasing), minimum-jerk segments
    points: list[list[float]] = []
    t: list[float] = []
    # circle: centre (m, world), radius (m), normal (the plane's normal, counter-clockwise about it)
    center: list[float] | None = None
    radius: float = 0.0
    normal: list[float] = [0.0, 0.0, 1.0]
    period: float = 0.0  # s per turn at full speed
    turns: float = 1.0
    ramp: float = 1.0  # s, phase speed ramps 0 -> full (and back to 0 at the end)
    start_angle: float | None = None  # rad from the centre-to-start direction; None: nearest point
    # IK
    sample_dt: float = 0.01  # s between IK instants
    tolerance: float = 1e-3  # m, largest IK position residual accepted
    max_iterations: int = 200  # per instant
    posture_cost: float = 1e-3  # pull towards q0 in the null space (redundant arms)


# ------------------------------------------------------------------------------------- paths
def _smoothstep_integral(s):
    """P(s) = int_0^s (10 u^3 - 15 u^4 + 6 u^5) du, s clipped to [0, 1] (P(1) = 1/2)."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 4 * (2.5 + s * (-3.0 + s))


def circle_path(center, radius, normal, period, turns, ramp, p_start, start_angle=None):
    """(duration, p(t)) of a circle travelled ``turns`` times at 2 pi / period rad/s, the phase
    speed ramping smoothly (minimum-jerk speed profile) up over ``ramp`` s and down at the end:
    at rest at both ends. It starts at the point nearest ``p_start`` (or ``start_angle`` rad
    from there, counter-clockwise about ``normal``)."""
    c = np.asarray(center, float)
    nrm = np.asarray(normal, float)
    nrm = nrm / np.linalg.norm(nrm)
    d = np.asarray(p_start, float) - c
    u = d - nrm * (d @ nrm)
    if np.linalg.norm(u) < 1e-9:  # the start projects to the centre: any in-plane direction
        u = np.cross(nrm, [1.0, 0.0, 0.0])
        if np.linalg.norm(u) < 1e-9:
            u = np.cross(nrm, [0.0, 1.0, 0.0])
    u = u / np.linalg.norm(u)
    v = np.cross(nrm, u)
    w = 2 * np.pi / period
    a0 = 0.0 if start_angle is None else float(start_angle)
    T = turns * period + ramp

    def p(t):
        t = np.asarray(t, float)
        g = ramp * _smoothstep_integral(t / ramp) + np.maximum(0.0, t - ramp) \
            - ramp * _smoothstep_integral((t - (T - ramp)) / ramp) if ramp > 0 else np.clip(t, 0, T)
        th = a0 + w * g
        return c + radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)

    return T, p


def waypoint_path(points, t):
    """(duration, p(t)) of straight minimum-jerk segments between the points, at rest at each."""
    ref = Waypoints(np.asarray(points, float), np.asarray(t, float))

    def p(ts):
        buf = [np.zeros((len(ts), 3)) for _ in range(3)]
        ref._fill_times(np.asarray(ts, float), *buf)
        return buf[0]

    return float(t[-1]), p


# ------------------------------------------------------------------------------------- IK
class CartesianPath(Table):
    """The joint spline of an IK'd end-effector path; ``t_ik``, ``q_ik`` (the IK samples),
    ``p_ik`` (the path points, m) and ``ik_seconds`` (the time the IK took) are kept."""

    check_key = "reference"


def _frame(model: mujoco.MjModel, name: str, frame_type: str) -> tuple[str, int]:
    if frame_type in ("auto", "site"):
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        if i >= 0:
            return "site", i
        if frame_type == "site":
            raise ConfigValueError("reference.frame", f"the model has no site {name!r}")
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if i < 0:
        raise ConfigValueError("reference.frame", f"the model has no site or body {name!r}")
    return "body", i


def _fk(model, data, q, ftype, fid):
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    return (data.site_xpos[fid] if ftype == "site" else data.xpos[fid]).copy()


def solve_path(model: mujoco.MjModel, frame: str, times: np.ndarray, points: np.ndarray, q0: np.ndarray,
               frame_type: str = "auto", orientation: str = "hold", tolerance: float = 1e-3,
               max_iterations: int = 200, posture_cost: float = 1e-3, key: str = "reference") -> np.ndarray:
    """Joint configurations (K, nq) putting ``frame`` at ``points`` (K, 3) at ``times`` (K,), each
    solved by mink warm-started from the previous one, the first from ``q0``. Raises
    ConfigValueError naming ``key`` at the first point out of reach or out of the joint range."""
    import mink

    ftype, fid = _frame(model, frame, frame_type)
    cfg = mink.Configuration(model, q=np.asarray(q0, float))
    task = mink.FrameTask(frame, ftype, position_cost=1.0, orientation_cost=1.0 if orientation == "hold" else 0.0,
                          lm_damping=1e-6)
    posture = mink.PostureTask(model, cost=posture_cost)
    posture.set_target(np.asarray(q0, float))
    limits = [mink.ConfigurationLimit(model)]
    start = cfg.get_transform_frame_to_world(frame, ftype)
    rot = start.rotation()
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    limited = model.jnt_limited.astype(bool)
    data = mujoco.MjData(model)
    out = np.zeros((len(times), model.nq))
    stop = min(tolerance * 1e-3, 1e-6)
    iterations = 0
    for k, (tk, pk) in enumerate(zip(times, points)):
        task.set_target(mink.SE3.from_rotation_and_translation(rot, pk))
        for _ in range(max_iterations):
            err = task.compute_error(cfg)
            if np.linalg.norm(err[:3]) < stop and (orientation == "free" or np.linalg.norm(err[3:]) < 1e-5):
                break
            vel = mink.solve_ik(cfg, [task, posture], 1.0, "daqp", damping=1e-9, limits=limits)
            cfg.integrate_inplace(vel, 1.0)
            iterations += 1
            if np.linalg.norm(vel) < 1e-9:  # converged (the posture term may keep a tiny error)
                break
        q = cfg.q.copy()
        resid = float(np.linalg.norm(_fk(model, data, q, ftype, fid) - pk))
        where = f"at t = {tk:.4g} s, point ({pk[0]:.4g}, {pk[1]:.4g}, {pk[2]:.4g}) m"
        if not np.isfinite(resid) or resid > tolerance:
            near = limited & ((q - lo < 1e-3) | (hi - q < 1e-3))
            why = (f"joint(s) {np.flatnonzero(near).tolist()} at their range limit" if near.any()
                   else "outside the workspace")
            raise ConfigValueError(key, f"the path leaves the reachable set {where}: IK residual "
                                        f"{resid * 1e3:.3g} mm > tolerance {tolerance * 1e3:.3g} mm ({why})")
        bad = limited & ((q < lo - 1e-9) | (q > hi + 1e-9))
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise ConfigValueError(key, f"the path leaves the joint range {where}: q[{j}] = {q[j]:.4g} "
                                        f"outside [{lo[j]:.4g}, {hi[j]:.4g}] rad")
        out[k] = q
    solve_path.last_iterations = iterations
    return out


def _vec3(value, key):
    if value is None or len(value) != 3:
        raise ConfigValueError(key, f"expected 3 coordinates (m, world frame), got {value!r}")
    return np.asarray(value, float)


@register_reference("cartesian", CartesianRefCfg,
                    "end-effector waypoints or a circle (world frame), IK'd on the scenario's model into a C2 joint spline")
def _build_cartesian(p: CartesianRefCfg, ctx: ReferenceContext) -> CartesianPath:
    import time

    n, model = ctx.n, ctx.model  # the scenario's own model, compiled once by the build
    if model.nq != n:  # a caller's context, not a scenario (whose model has its n joints)
        raise ConfigValueError("reference.kind", f"the context's model has {model.nq} joints, the scenario {n}")
    q0 = np.array(ctx.q0, float)  # rad, the IK's first seed: the scenario's initial.q
    for name, val in (("sample_dt", p.sample_dt), ("tolerance", p.tolerance)):
        if not val > 0:
            raise ConfigValueError(f"reference.{name}", f"must be > 0, got {val!r}")
    ftype, fid = _frame(model, p.frame, p.frame_type)
    p_start = _fk(model, mujoco.MjData(model), q0, ftype, fid)

    if (p.center is None) == (not p.points):
        raise ConfigValueError("reference", "give either points and t (waypoints) or center (a circle), not both")
    if p.center is not None:
        field = "radius"
        c = _vec3(p.center, "reference.center")
        nrm = _vec3(p.normal, "reference.normal")
        if not np.linalg.norm(nrm) > 0:
            raise ConfigValueError("reference.normal", "must not be zero")
        if not p.radius > 0:
            raise ConfigValueError("reference.radius", f"must be > 0, got {p.radius!r}")
        if not p.period > 0:
            raise ConfigValueError("reference.period", f"must be > 0, got {p.period!r}")
        if not p.turns > 0:
            raise ConfigValueError("reference.turns", f"must be > 0, got {p.turns!r}")
        if p.period < 8 * p.sample_dt:  # fewer IK instants a turn and the joint spline cuts corners, or aliases
            raise ConfigValueError("reference.period", f"{p.period!r} s is less than 8 IK instants a turn "
                                                       f"(sample_dt = {p.sample_dt:.4g} s): lower sample_dt")
        if not (0 <= p.ramp <= p.turns * p.period):
            raise ConfigValueError("reference.ramp", f"must be in [0, turns * period] = "
                                                     f"[0, {p.turns * p.period:.4g}] s, got {p.ramp!r}")
        T, path = circle_path(c, p.radius, nrm, p.period, p.turns, p.ramp, p_start, p.start_angle)
    else:
        field = "points"
        pts = np.array([_vec3(x, f"reference.points[{k}]") for k, x in enumerate(p.points)])
        t = np.asarray(p.t, float)
        if len(pts) < 2:
            raise ConfigValueError("reference.points", f"needs at least 2 points, got {len(pts)}")
        if len(t) != len(pts):
            raise ConfigValueError("reference.t", f"expected {len(pts)} times (one per point), got {len(t)}")
        if t[0] != 0.0:
            raise ConfigValueError("reference.t[0]", f"the first time must be 0, got {float(t[0])!r}")
        for k in range(1, len(t)):
            if not t[k] > t[k - 1]:
                raise ConfigValueError(f"reference.t[{k}]", f"times must increase: {float(t[k])!r} after {float(t[k - 1])!r}")
            if t[k] - t[k - 1] < p.sample_dt:  # the IK instants could step over the segment, its point too
                raise ConfigValueError(f"reference.t[{k}]", f"the segment from t = {float(t[k - 1]):.6g} s lasts "
                                                            f"{float(t[k] - t[k - 1]):.4g} s, less than sample_dt = "
                                                            f"{p.sample_dt:.4g} s between IK instants: lower sample_dt")
        T, path = waypoint_path(pts, t)

    steps = max(2, int(np.ceil(T / p.sample_dt - 1e-9)) + 1)
    if steps > MAX_IK_SAMPLES:
        raise ConfigValueError("reference.sample_dt", f"a path of {T:.4g} s sampled every {p.sample_dt:g} s is {steps} "
                                                      f"IK instants, more than {MAX_IK_SAMPLES} (about 2 min of IK at "
                                                      f"1.2 ms an instant): raise sample_dt or shorten the path")
    # t, the points, the joint samples, the spline and its check on 10 x the instants (3 rows of n each)
    resources.check_bytes("reference.sample_dt", resources.WORD * steps * (4 + n + 30 * n + 10)
                          + spline_bytes(steps, n), f"{steps} IK instants of {n} joints")
    t_ik = np.linspace(0.0, T, steps)
    p_ik = path(t_ik)
    t0 = time.perf_counter()
    q_ik = solve_path(model, p.frame, t_ik, p_ik, q0, p.frame_type, p.orientation, p.tolerance,
                      p.max_iterations, p.posture_cost, key=f"reference.{field}")
    ik_seconds = time.perf_counter() - t0
    ref = CartesianPath(t_ik, q_ik, "clamped")
    ref.check_key = f"reference.{field}"
    ref.t_ik, ref.q_ik, ref.p_ik, ref.ik_seconds = t_ik, q_ik, p_ik, ik_seconds
    ref.frame, ref.frame_kind, ref.frame_id, ref.model = p.frame, ftype, fid, model
    # The spline between the samples must stay in the joint range too: the exact extremes of
    # each cubic, so no excursion hides between two IK instants.
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    limited = model.jnt_limited.astype(bool)
    qlo, xlo, qhi, xhi = cubic_range(*ref.coef, np.diff(t_ik)[:, None])
    bad = limited & ((qlo < lo) | (qhi > hi))
    if bad.any():
        r, j = np.argwhere(bad)[0]
        below = qlo[r, j] < lo[j]
        t_bad = float(t_ik[r] + (xlo if below else xhi)[r, j])
        value = float((qlo if below else qhi)[r, j])
        pt = path(np.array([t_bad]))[0]
        raise ConfigValueError(f"reference.{field}", f"the path leaves the joint range at t = {t_bad:.4g} s, "
                                                     f"point ({pt[0]:.4g}, {pt[1]:.4g}, {pt[2]:.4g}) m: q[{j}] = "
                                                     f"{value:.4g} outside [{lo[j]:.4g}, {hi[j]:.4g}] rad")
    return ref
