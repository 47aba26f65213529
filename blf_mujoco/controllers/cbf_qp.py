"""A control-barrier-function QP safety filter (kind ``cbf_qp``) around a nominal tracking law.

Per control period the nominal torque tau_nom is filtered by one quadratic program over
x = (tau, s_v, s_q) (n torques in N m, n velocity slacks and n position slacks in rad/s^2):

    minimise    ||tau - tau_nom||^2 + rho (||s_v||^2 + ||s_q||^2)
    subject to  the CBF conditions below (each relaxed by its joint's slack),
                -tau_d <= tau <= tau_d   (hard box bounds),   s_v >= 0,  s_q >= 0.

The conditions are affine in tau through the nominal model's forward dynamics

    q'' = M(q)^-1 (tau - bias(q, q') + passive(q, q')) = f0 + A tau,
    A = M^-1,  f0 = M^-1 (passive - bias)                 (rad/s^2; ctx.nominal, never the plant)

Velocity box |q'_i| <= b2_i, first-order CBF (h' + alpha_v h >= -s_v), ``velocity_barrier``:

- ``"linear"`` (default): h = b2 - q' and h = b2 + q', h' = -q'' and +q'':
      A_i tau - s_v_i <=  alpha_v (b2_i - q'_i) - f0_i
     -A_i tau - s_v_i <=  alpha_v (b2_i + q'_i) + f0_i
- ``"quadratic"``: h = b2^2 - q'^2, h' = -2 q' q'':
      2 q'_i A_i tau - s_v_i <= alpha_v (b2_i^2 - q'_i^2) - 2 q'_i f0_i

Position box |q_i - c_i| <= b1_i, second-order (exponential / high-order) CBF: for
h = b1 - (q - c) (and h = b1 + (q - c)), psi1 = h' + alpha1 h, require psi1' + alpha2 psi1 >= -s_q,
i.e. h'' + (alpha1 + alpha2) h' + alpha1 alpha2 h >= -s_q:

      A_i tau - s_q_i <= alpha1 alpha2 (b1_i - (q_i - c_i)) - (alpha1 + alpha2) q'_i - f0_i
     -A_i tau - s_q_i <= alpha1 alpha2 (b1_i + (q_i - c_i)) + (alpha1 + alpha2) q'_i + f0_i

The slacks make every QP feasible (the torque box alone is); with rho large they stay 0 unless the
torque bound cannot meet a CBF condition. The slack is recorded; a step with a slack above
``_SLACK_TOL`` is reported infeasible (``feasible`` = 0). If the solver fails, tau_nom clipped to
tau_d is sent and the failure is counted.

The nominal law (``nominal``):

- ``"ctc"``: tau_nom = M(q) (y_d'' - kd e1' - kp e1) + bias - passive    (kp 1/s^2, kd 1/s)
- ``"pd_gravity"``: tau_nom = -kp e1 - kd e1' + G(q)                   (kp N m/rad, kd N m s/rad)

with e1 = q - y_d (rad), e1' = q' - y_d' (rad/s), all from the controller's nominal model.

The QP is solved through :mod:`qpsolvers` with the solver named by ``solver`` (``daqp`` by default:
fastest measured per step, see docs/cbf_qp.md), warm-started with the previous solution. P, q, G, h
and the bounds are preallocated and updated in place each step.
"""

from __future__ import annotations

import time
import warnings
from typing import Annotated, ClassVar, Literal

import mujoco
import numpy as np
from pydantic import Field

from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.references import RefSample
from blf_mujoco.schema import NonNegativeFloat, PositiveFloat, PosPerJoint, StrictModel, Tunable

#: A slack above this (rad/s^2) means the CBF conditions could not all hold at that step.
_SLACK_TOL = 1e-6
#: |tau - tau_nom| (max norm, N m) above which the filter counts as having acted.
_ACT_TOL = 1e-9
#: Solver options forwarded through qpsolvers (tight tolerances for the first-order solvers).
_SOLVER_OPTIONS = {
    "daqp": {},
    "osqp": {"eps_abs": 1e-7, "eps_rel": 1e-7, "polish": True, "max_iter": 20000},
    "proxqp": {"eps_abs": 1e-9, "backend": "dense"},
}


class CBFQPController(Controller):
    """Nominal law (computed torque or PD + gravity) filtered by a CBF QP; see the module docstring."""

    def __init__(self, n, nominal_model, q_center, b1, b2, tau_d, kp, kd, nominal_law, alpha_v, alpha1,
                 alpha2, rho, rho_l1, margin, velocity_barrier, solver, solve_qp, delta=None, mass_error=0.0,
                 learned=None):
        self.n = n
        self.model = nominal_model
        self.q_center = np.asarray(q_center, dtype=float).copy()  # rad
        self.margin = float(margin)  # fraction of the box kept in reserve (sampling, model error)
        self.b1 = np.asarray(b1, dtype=float) * (1.0 - self.margin)  # rad, the box the CBFs keep
        self.b2 = np.asarray(b2, dtype=float) * (1.0 - self.margin)  # rad/s
        self.tau_d = np.asarray(tau_d, dtype=float).copy()  # N m
        self.kp = np.asarray(kp, dtype=float)  # 1/s^2 (ctc) or N m/rad (pd_gravity)
        self.kd = np.asarray(kd, dtype=float)  # 1/s (ctc) or N m s/rad (pd_gravity)
        self.nominal_law = nominal_law
        self.alpha_v = float(alpha_v)  # 1/s
        self.alpha1 = float(alpha1)  # 1/s
        self.alpha2 = float(alpha2)  # 1/s
        self.rho = float(rho)  # (N m)^2 / (rad/s^2)^2, quadratic slack weight
        self.rho_l1 = float(rho_l1)  # (N m)^2 / (rad/s^2), linear (exact-penalty) slack weight
        self.velocity_barrier = velocity_barrier
        self.solver = solver
        self._solve_qp = solve_qp
        self._options = dict(_SOLVER_OPTIONS[solver])
        # Recorded signals (overwritten in place; never rebound).
        self.e1 = np.zeros(n)  # rad
        self.e1_dot = np.zeros(n)  # rad/s
        self.tau_nom = np.zeros(n)  # N m
        self.tau_correction = np.zeros(n)  # N m, tau - tau_nom
        self.slack_qd = np.zeros(n)  # rad/s^2, velocity CBF slack
        self.slack_q = np.zeros(n)  # rad/s^2, position CBF slack
        self.feasible = np.zeros(n)  # 1.0: every CBF condition held with zero slack (same on each joint)
        self.signals = {"e1": self.e1, "e1_dot": self.e1_dot, "tau_nom": self.tau_nom,
                        "tau_correction": self.tau_correction, "slack_qd": self.slack_qd,
                        "slack_q": self.slack_q, "feasible": self.feasible}
        self.barriers = {}
        # Work arrays.
        self._bias = np.zeros(n)
        self._passive = np.zeros(n)
        self._g = np.zeros(n)
        self._acc = np.zeros(n)  # rad/s^2
        self._f0 = np.zeros(n)  # rad/s^2, M^-1 (passive - bias)
        self._rhs = np.zeros((1, n))
        self._sol = np.zeros((1, n))
        self._A = np.zeros((n, n))  # M^-1 (symmetric)
        self._eye = np.eye(n)
        self._dq = np.zeros(n)
        self._tmp = np.zeros(n)
        nv = 1 if velocity_barrier == "quadratic" else 2
        self._nv_rows = nv * n
        nb = nv * n + 2 * n  # the CBF conditions, one row each: a_r q''_j(r) <= c_r
        # Model error (cbf_robust, docs/rivals.md): q''_true = f0 + A tau + d, |d_j| <= delta_j +
        # eps |(A tau)_j|. delta (rad/s^2) enters h, eps doubles the rows (both signs of |.|).
        self.delta = np.zeros(n) if delta is None else np.asarray(delta, dtype=float).copy()  # rad/s^2
        self.mass_error = float(mass_error)  # eps, relative
        self._nb = nb
        m = nb if self.mass_error == 0.0 else 2 * nb
        nx = 3 * n
        # Learned drift (cbf_lwnn): f0 += d_hat, from a LearnedDrift (None: the nominal model alone).
        self.learned = learned
        if learned is not None:
            self.signals.update(learned.signals)
        # Per row r: its joint j(r), its coefficient a_r on q''_j(r) and its right-hand side c_r.
        r = np.arange(n)
        self._row_joint = np.concatenate([r] * (nv + 2))
        self._a = np.ones(nb)
        if nv == 2:
            self._a[n:2 * n] = -1.0
        self._a[self._nv_rows + n:] = -1.0
        self._c = np.zeros(nb)
        self._abs_a = np.zeros(nb)
        self._a_eps = np.zeros(nb)
        self._Arows = np.zeros((nb, n))
        self._fr = np.zeros(nb)
        # The QP in qpsolvers' form: min 1/2 x'Px + q'x  s.t.  G x <= h,  lb <= x <= ub.
        self.P = np.zeros((nx, nx))
        self.P[np.arange(n), np.arange(n)] = 2.0
        self.P[np.arange(n, nx), np.arange(n, nx)] = 2.0 * self.rho
        self.qvec = np.zeros(nx)
        self.qvec[n:] = self.rho_l1  # exact penalty: s = 0 whenever the hard conditions can hold
        self.G = np.zeros((m, nx))
        self.h = np.zeros(m)
        self.lb = np.concatenate([-self.tau_d, np.zeros(2 * n)])
        self.ub = np.concatenate([self.tau_d, np.full(2 * n, np.inf)])
        self.x0 = np.zeros(nx)  # warm start: the last solution
        # Constant slack columns: -1 on the joint's slack (the robust copy of a row shares its slack).
        for base in (0, nb) if m == 2 * nb else (0,):
            for k in range(nv):
                self.G[base + k * n + r, n + r] = -1.0
            self.G[base + self._nv_rows + r, 2 * n + r] = -1.0
            self.G[base + self._nv_rows + n + r, 2 * n + r] = -1.0
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.steps = 0
        self.acted = 0
        self.infeasible_steps = 0
        self.qp_failures = 0
        self.worst_slack = 0.0
        self.max_correction = 0.0
        self.solve_time = 0.0
        self.x0[:] = 0.0
        self.last_error = None

    def reset(self, q, qd, ref: RefSample) -> None:
        self._reset_counters()
        if self.learned is not None:
            self.learned.reset()

    # ------------------------------------------------------------------ one control period
    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        n = self.n
        np.subtract(q, ref.yd, out=self.e1)
        np.subtract(qd, ref.yd_dot, out=self.e1_dot)
        if self.nominal_law == "pd_gravity":
            self.model.gravity(q, self._g)
        M = self.model.dynamics(q, qd, self._bias, self._passive)  # factorises M for mj_solveM
        nm = self.model
        mujoco.mj_solveM(nm.model, nm.data, self._A, self._eye)  # rows of M^-1 (symmetric)
        np.subtract(self._passive, self._bias, out=self._rhs[0])
        mujoco.mj_solveM(nm.model, nm.data, self._sol, self._rhs)
        f0 = self._f0
        f0[:] = self._sol[0]
        if self.learned is not None:  # f0 + d_hat: the nominal drift plus what the LWNN has learned
            self.learned.estimate(q, qd, f0)
        # Nominal torque.
        if self.nominal_law == "ctc":
            np.multiply(self.kp, self.e1, out=self._acc)
            np.multiply(self.kd, self.e1_dot, out=self._tmp)
            self._acc += self._tmp
            np.subtract(ref.yd_ddot, self._acc, out=self._acc)
            if self.learned is not None:  # cancel d_hat too: tau_nom = M (a - d_hat) + bias - passive
                self._acc -= self.learned.d_hat
            np.dot(M, self._acc, out=self.tau_nom)
            self.tau_nom += self._bias
            self.tau_nom -= self._passive
        else:
            np.multiply(self.kp, self.e1, out=self.tau_nom)
            np.multiply(self.kd, self.e1_dot, out=self._tmp)
            self.tau_nom += self._tmp
            np.negative(self.tau_nom, out=self.tau_nom)
            self.tau_nom += self._g
        # QP data, in place.
        np.negative(self.tau_nom, out=self.qvec[:n])  # 1/2 x'Px + q'x with P = 2 I on tau
        self.qvec[:n] *= 2.0
        self._rows(q, qd)
                # Solve.
        t0 = time.perf_counter()
        try:
            if self.solver == "osqp":  # qpsolvers warns on each dense-to-sparse conversion and inexact exit
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    x = self._solve_qp(self.P, self.qvec, self.G, self.h, lb=self.lb, ub=self.ub,
                                       solver=self.solver, initvals=self.x0, **self._options)
            else:
                x = self._solve_qp(self.P, self.qvec, self.G, self.h, lb=self.lb, ub=self.ub,
                                   solver=self.solver, initvals=self.x0, **self._options)
        except Exception as exc:  # noqa: BLE001  (a solver error is counted, the step falls back)
            self.last_error = f"{type(exc).__name__}: {exc}"
            x = None
        self.solve_time += time.perf_counter() - t0
        self.steps += 1
        if x is None or not np.all(np.isfinite(x)):
            self.qp_failures += 1
            np.clip(self.tau_nom, -self.tau_d, self.tau_d, out=tau)
            self.slack_qd[:] = 0.0  # unknown: the failure is counted instead
            self.slack_q[:] = 0.0
            self.feasible[:] = 0.0
            self.infeasible_steps += 1
        else:
            self.x0[:] = x
            np.clip(x[:n], -self.tau_d, self.tau_d, out=tau)  # solver tolerance: keep the hard box exact
            np.maximum(x[n:2 * n], 0.0, out=self.slack_qd)
            np.maximum(x[2 * n:], 0.0, out=self.slack_q)
            worst = max(float(self.slack_qd.max()), float(self.slack_q.max()))
            self.worst_slack = max(self.worst_slack, worst)
            ok = worst <= _SLACK_TOL
            self.feasible[:] = 1.0 if ok else 0.0
            if not ok:
                self.infeasible_steps += 1
        if self.learned is not None:  # what the model (with d_hat) predicts this torque does
            np.dot(self._A, tau, out=self._tmp)
            self.learned.predict(self._tmp)
        np.subtract(tau, self.tau_nom, out=self.tau_correction)
        corr = float(np.abs(self.tau_correction).max())
        self.max_correction = max(self.max_correction, corr)
        if corr > _ACT_TOL:
            self.acted += 1

    def _rows(self, q, qd) -> None:
        """G and h of every CBF condition a_r q''_j <= c_r with q'' = f0 + A tau (+ d):

            (a_r + eps |a_r|) A_j tau - s <= c_r - a_r f0_j - |a_r| delta_j
            (a_r - eps |a_r|) A_j tau - s <= c_r - a_r f0_j - |a_r| delta_j   (only with eps > 0)

        the worst case over |d_j| <= delta_j + eps |(A tau)_j| (a x + eps |x| <= c is the pair
        (a +- eps) x <= c); eps = delta = 0 gives the rows of the module docstring."""
        n, nb, f0, tmp = self.n, self._nb, self._f0, self._tmp
        a, c = self._a, self._c
        np.subtract(q, self.q_center, out=self._dq)
        if self.velocity_barrier == "linear":  # a = +1, -1
            np.subtract(self.b2, qd, out=c[:n])
            c[:n] *= self.alpha_v
            np.add(self.b2, qd, out=c[n:2 * n])
            c[n:2 * n] *= self.alpha_v
        else:  # a = 2 q'
            np.multiply(qd, 2.0, out=a[:n])
            np.multiply(qd, qd, out=tmp)
            np.subtract(self.b2 * self.b2, tmp, out=c[:n])
            c[:n] *= self.alpha_v
        r0 = self._nv_rows
        a12, a1p2 = self.alpha1 * self.alpha2, self.alpha1 + self.alpha2
        cp, cm = c[r0:r0 + n], c[r0 + n:r0 + 2 * n]
        np.subtract(self.b1, self._dq, out=cp)
        cp *= a12
        np.multiply(qd, a1p2, out=tmp)
        cp -= tmp
        np.add(self.b1, self._dq, out=cm)
        cm *= a12
        cm += tmp
        # h = c - a f0_j - |a| delta_j
        G, h = self.G, self.h
        np.take(f0, self._row_joint, out=self._fr)
        np.multiply(a, self._fr, out=self._fr)
        np.subtract(c, self._fr, out=h[:nb])
        np.abs(a, out=self._abs_a)
        np.take(self.delta, self._row_joint, out=self._fr)
        self._fr *= self._abs_a
        h[:nb] -= self._fr
        np.take(self._A, self._row_joint, axis=0, out=self._Arows)
        if self.mass_error == 0.0:
            np.multiply(self._Arows, a[:, None], out=G[:nb, :n])
            return
        np.multiply(self._abs_a, self.mass_error, out=self._a_eps)
        np.add(a, self._a_eps, out=self._fr)
        np.multiply(self._Arows, self._fr[:, None], out=G[:nb, :n])
        np.subtract(a, self._a_eps, out=self._fr)
        np.multiply(self._Arows, self._fr[:, None], out=G[nb:, :n])
        h[nb:] = h[:nb]

    def summary(self) -> dict:
        steps = max(self.steps, 1)
        return {
            "cbf_solver": self.solver,
            "cbf_filter_active_fraction": self.acted / steps,
            "cbf_worst_slack": float(self.worst_slack),
            "cbf_infeasible_steps": int(self.infeasible_steps),
            "cbf_qp_failures": int(self.qp_failures),
            "cbf_max_correction": float(self.max_correction),
            "cbf_mean_solve_time_us": 1e6 * self.solve_time / steps,
            **({"cbf_mass_error": self.mass_error, "cbf_delta_max": float(self.delta.max())}
               if self.mass_error or self.delta.any() else {}),
            **(self.learned.summary() if self.learned is not None else {}),
        }


class CBFQPParams(StrictModel):
    """``[controller]`` of kind ``cbf_qp`` (see the module docstring for the CBF conditions)."""

    kind: Literal["cbf_qp"] = "cbf_qp"  # subclasses (cbf_robust, cbf_lwnn) override it
    #: blf-mujoco tune: the nominal law's gains as ctc's (for nominal = "ctc", the presets'; give
    #: pd_gravity's, in N m per rad, with tune --range) and the class-K rates of the barriers
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(1.0, 2500.0), "kd": Tunable(0.5, 250.0),
                                             "alpha1": Tunable(1.0, 100.0), "alpha2": Tunable(1.0, 100.0),
                                             "alpha_v": Tunable(1.0, 200.0)}
    nominal: Literal["ctc", "pd_gravity"] = "ctc"  # the nominal law filtered by the QP
    kp: PosPerJoint  # 1/s^2 (ctc) or N m/rad (pd_gravity)
    kd: PosPerJoint  # 1/s (ctc) or N m s/rad (pd_gravity)
    alpha_v: PositiveFloat = 20.0  # 1/s, velocity CBF: h' + alpha_v h >= -s_v
    alpha1: PositiveFloat = 10.0  # 1/s, position CBF: psi1 = h' + alpha1 h
    alpha2: PositiveFloat = 10.0  # 1/s, position CBF: psi1' + alpha2 psi1 >= -s_q
    rho: PositiveFloat = 1e6  # (N m)^2 per (rad/s^2)^2: quadratic slack penalty
    rho_l1: NonNegativeFloat = 1e6  # (N m)^2 per rad/s^2: linear slack penalty (exact penalty; 0: off)
    margin: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.01  # fraction of b1, b2 held in reserve
    velocity_barrier: Literal["linear", "quadratic"] = "linear"  # h = b2 -+ q' or h = b2^2 - q'^2
    solver: Literal["daqp", "osqp", "proxqp"] = "daqp"  # through qpsolvers; daqp measured fastest


@register_controller("cbf_qp", CBFQPParams,
                     "CBF-QP safety filter (position, velocity, torque box) around computed torque or "
                     "PD + gravity on the controller's nominal model")
def build_cbf_qp(p: CBFQPParams, ctx: ControllerContext) -> CBFQPController:
    return build_filter(p, ctx)


def build_filter(p: CBFQPParams, ctx: ControllerContext, **extra) -> CBFQPController:
    """The filter of ``p`` (a CBFQPParams or a subclass's), with ``extra`` constructor arguments
    (``delta``, ``mass_error``: cbf_robust; ``learned``: cbf_lwnn)."""
    try:
        import qpsolvers
    except ImportError:
        raise ConfigValueError("controller.kind", f"{p.kind} needs the qpsolvers package "
                                                  "(pip install qpsolvers daqp osqp)") from None
    if p.solver not in qpsolvers.available_solvers:
        raise ConfigValueError("controller.solver",
                               f"the QP solver {p.solver!r} is not installed; available: "
                               f"{', '.join(s for s in ('daqp', 'osqp', 'proxqp') if s in qpsolvers.available_solvers)}")
    for dt_rate, name in ((p.alpha_v, "alpha_v"), (p.alpha1, "alpha1"), (p.alpha2, "alpha2")):
        if dt_rate * ctx.dt >= 1.0:
            raise ConfigValueError(f"controller.{name}",
                                   f"{name} * dt = {dt_rate * ctx.dt:.3g} must be below 1 (the CBF "
                                   f"condition is sampled once per control period of {ctx.dt:g} s)")
    return CBFQPController(ctx.n, ctx.nominal, ctx.q_center, ctx.b1, ctx.b2, ctx.tau_d, p.kp, p.kd,
                           p.nominal, p.alpha_v, p.alpha1, p.alpha2, p.rho, p.rho_l1, p.margin,
                           p.velocity_barrier, p.solver,
                           qpsolvers.solve_qp, **extra)
