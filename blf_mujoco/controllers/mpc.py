"""Box-constrained linear MPC on the feedback-linearised arm (kind ``mpc``; docs/rivals.md).

With the controller's nominal model (never the plant's), tau = M_n(q) v + h_n(q, q'), h_n = bias -
passive, turns each joint into a double integrator q'' = v. Over N stages of length T (a multiple
of the control period), v held per stage,

    q_{k+1} = q_k + T q'_k + T^2/2 v_k,     q'_{k+1} = q'_k + T v_k,

the condensed QP over x = (v_0 .. v_{N-1}, s_q, s_v) (N n accelerations in rad/s^2, n position
slacks in rad, n velocity slacks in rad/s) is, per control period,

    minimise   sum_{k=1..N} |q_k - y_d(t_k)|^2_Wq + |q'_k - y_d'(t_k)|^2_Wv
               + sum_{k=0..N-1} |v_k - y_d''(t_k)|^2_R + rho (|s_q|^2 + |s_v|^2) + rho_l1 (sum s_q + sum s_v)
    subject to |q_k - c| <= b1' + s_q,  |q'_k| <= b2' + s_v        (k = 1..N: soft state box)
               -tau_d <= M_n(q) v_k + h_n(q, q') <= tau_d          (k = 0..N-1: hard, M_n and h_n
                                                                      frozen at the current state)
               s_q >= 0, s_v >= 0

with t_k = t + k T and b1' = (1 - margin) b1, b2' = (1 - margin) b2 (the reserve covers the
position between the stage knots and the model error). One slack per joint over the whole horizon
(an L-infinity exact penalty, Kerrigan & Maciejowski 2000): the QP is always feasible (v = -M_n^-1
h_n gives tau = 0), and a slack above ``_SLACK_TOL`` means the predicted box could not be held.
The torque of stage 0 is exact at the current state; tau = M_n v_0 + h_n is applied (clipped to
tau_d against solver tolerance). The reference is previewed over the horizon (it is a planned
trajectory: ``Reference.fill`` at the control rate, one block at a time).

The Hessian is constant (the dynamics are linear and time-invariant), the state rows of the
constraint matrix are constant, only the torque rows (M_n) and the right-hand sides change. The QP
is solved through qpsolvers (daqp by default, as cbf_qp), warm-started, every ``solve_every``
periods (in between, the last v_0 is applied through the current M_n and h_n).
"""

from __future__ import annotations

import time
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import Field

from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.references import RefSample
from blf_mujoco.schema import NonNegativeFloat, PositiveFloat, PosPerJoint, StrictModel, Tunable

#: A slack above this (rad, rad/s) means the predicted box could not be held at that step.
_SLACK_TOL = 1e-6
#: Rows of the reference preview filled at a time (control periods).
_PREVIEW_BLOCK = 2048


class MPCController(Controller):
    def __init__(self, n, dt, nominal, reference, q_center, b1, b2, tau_d, horizon, stage_periods, w_q, w_qd,
                 w_v, rho, rho_l1, margin, solve_every, solver, solve_qp):
        self.n = n
        self.dt = float(dt)  # s, control period
        self.model = nominal
        self.reference = reference
        self.N = int(horizon)
        self.m = int(stage_periods)  # control periods per stage
        self.T = self.m * self.dt  # s, stage length
        self.q_center = np.asarray(q_center, float).copy()  # rad
        self.b1 = np.asarray(b1, float) * (1.0 - margin)  # rad
        self.b2 = np.asarray(b2, float) * (1.0 - margin)  # rad/s
        self.tau_d = np.asarray(tau_d, float).copy()  # N m
        self.solve_every = int(solve_every)
        self.solver = solver
        self._solve_qp = solve_qp
        N, T, nN = self.N, self.T, self.N * n
        # Prediction: q_k = q0 + k T q'0 + sum_j Gq[k, j] v_j, q'_k = q'0 + sum_j Gv[k, j] v_j (k = 1..N).
        k = np.arange(1, N + 1)[:, None]
        j = np.arange(N)[None, :]
        gq = np.where(j < k, T * T * (k - j - 0.5), 0.0)
        gv = np.where(j < k, T, 0.0)
        eye = np.eye(n)
        Gq, Gv = np.kron(gq, eye), np.kron(gv, eye)  # (N n, N n), stage-major
        Wq = np.tile(np.asarray(w_q, float), N)  # 1/rad^2
        Wv = np.tile(np.asarray(w_qd, float), N)  # s^2/rad^2
        R = np.tile(np.asarray(w_v, float), N)  # s^4/rad^2
        self._kt = np.repeat(k[:, 0] * T, n)  # (N n,) k T for the free response
        nx = nN + 2 * n
        self.P = np.zeros((nx, nx))
        self.P[:nN, :nN] = 2.0 * (Gq.T @ (Wq[:, None] * Gq) + Gv.T @ (Wv[:, None] * Gv) + np.diag(R))
        self.P[nN:, nN:] = 2.0 * rho * np.eye(2 * n)
        self._Fq = 2.0 * Gq.T * Wq[None, :]  # f = Fq (Pq - r) + Fv (Pv - r') - 2 R a
        self._Fv = 2.0 * Gv.T * Wv[None, :]
        self._2R = 2.0 * R
        self.qvec = np.zeros(nx)
        self.qvec[nN:] = rho_l1
        # Rows: position (2 N n), velocity (2 N n), torque (2 N n).
        m_rows = 6 * nN
        self.G = np.zeros((m_rows, nx))
        self.h = np.zeros(m_rows)
        sq = np.kron(np.ones((N, 1)), eye)  # each stage's row on the joint's slack
        self.G[0:nN, :nN], self.G[nN:2 * nN, :nN] = Gq, -Gq
        self.G[0:2 * nN, nN:nN + n] = -np.vstack([sq, sq])
        self.G[2 * nN:3 * nN, :nN], self.G[3 * nN:4 * nN, :nN] = Gv, -Gv
        self.G[2 * nN:4 * nN, nN + n:] = -np.vstack([sq, sq])
        self._r_tau = 4 * nN
        self.lb = np.concatenate([np.full(nN, -np.inf), np.zeros(2 * n)])
        self.ub = np.full(nx, np.inf)
        self.x0 = np.zeros(nx)
        self._b1c_hi = np.tile(self.b1 + self.q_center, N)
        self._b1c_lo = np.tile(self.b1 - self.q_center, N)
        self._b2N = np.tile(self.b2, N)
        self._tdN = np.tile(self.tau_d, N)
        # Reference preview at the control rate.
        B = _PREVIEW_BLOCK + N * self.m + 1
        self._ref = [np.zeros((B, n)) for _ in range(3)]
        self._k0 = -B  # first step of the filled block (none yet)
        self._idx_q = np.arange(1, N + 1) * self.m  # offsets of t_k, k = 1..N
        self._idx_a = np.arange(N) * self.m  # offsets of t_k, k = 0..N-1
        self._r = np.zeros(nN)
        self._rd = np.zeros(nN)
        self._a = np.zeros(nN)
        self._Pq = np.zeros(nN)
        self._Pv = np.zeros(nN)
        self._hN = np.zeros(nN)
        self._tmp = np.zeros(nN)
        self._bias = np.zeros(n)
        self._passive = np.zeros(n)
        self._hn = np.zeros(n)
        # Recorded signals.
        self.e1 = np.zeros(n)  # rad
        self.v = np.zeros(n)  # rad/s^2, the applied stage-0 acceleration
        self.slack_q = np.zeros(n)  # rad
        self.slack_qd = np.zeros(n)  # rad/s
        self.signals = {"e1": self.e1, "v": self.v, "slack_q": self.slack_q, "slack_qd": self.slack_qd}
        self.barriers = {}
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.steps = self.solves = self.qp_failures = self.slack_steps = 0
        self.worst_slack = 0.0
        self.solve_time = 0.0
        self.x0[:] = 0.0
        self.last_error = None

    def reset(self, q, qd, ref: RefSample) -> None:
        self._reset_counters()
        self._k0 = -len(self._ref[0])

    def _preview(self, k: int) -> None:
        """r, r', a: y_d at t_k (k = 1..N), y_d' likewise, y_d'' at t_k (k = 0..N-1), stage-major."""
        B = len(self._ref[0])
        if k < self._k0 or k + self.N * self.m >= self._k0 + B:
            self._k0 = k
            self.reference.fill(k, self.dt, *self._ref)
        o = k - self._k0
        n = self.n
        yd, yd_dot, yd_ddot = self._ref
        np.take(yd, self._idx_q + o, axis=0, out=self._r.reshape(self.N, n))
        np.take(yd_dot, self._idx_q + o, axis=0, out=self._rd.reshape(self.N, n))
        np.take(yd_ddot, self._idx_a + o, axis=0, out=self._a.reshape(self.N, n))

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        np.subtract(q, ref.yd, out=self.e1)
        M = self.model.dynamics(q, qd, self._bias, self._passive)
        np.subtract(self._bias, self._passive, out=self._hn)
        if self.steps % self.solve_every == 0:
            self._solve(int(round(t / self.dt)), q, qd, M)
        self.steps += 1
        np.dot(M, self.v, out=tau)
        tau += self._hn
        np.clip(tau, -self.tau_d, self.tau_d, out=tau)

    def _solve(self, k, q, qd, M) -> None:
        n, N, nN = self.n, self.N, self.N * self.n
        self._preview(k)
        Pq, Pv = self._Pq, self._Pv  # free response (rad, rad/s)
        Pq.reshape(N, n)[:] = q
        Pv.reshape(N, n)[:] = qd
        np.multiply(Pv, self._kt, out=self._tmp)
        Pq += self._tmp
        f = self.qvec[:nN]
        np.subtract(Pq, self._r, out=self._tmp)
        np.dot(self._Fq, self._tmp, out=f)
        np.subtract(Pv, self._rd, out=self._tmp)
        f += np.dot(self._Fv, self._tmp, out=self._hN)
        np.multiply(self._2R, self._a, out=self._tmp)
        f -= self._tmp
        h, G, r = self.h, self.G, self._r_tau
        np.subtract(self._b1c_hi, Pq, out=h[0:nN])
        np.add(self._b1c_lo, Pq, out=h[nN:2 * nN])
        np.subtract(self._b2N, Pv, out=h[2 * nN:3 * nN])
        np.add(self._b2N, Pv, out=h[3 * nN:4 * nN])
        self._hN.reshape(N, n)[:] = self._hn
        np.subtract(self._tdN, self._hN, out=h[r:r + nN])
        np.add(self._tdN, self._hN, out=h[r + nN:r + 2 * nN])
        for s in range(N):
            G[r + s * n:r + (s + 1) * n, s * n:(s + 1) * n] = M
            np.negative(M, out=G[r + nN + s * n:r + nN + (s + 1) * n, s * n:(s + 1) * n])
        t0 = time.perf_counter()
        try:
            x = self._solve_qp(self.P, self.qvec, G, h, lb=self.lb, ub=self.ub, solver=self.solver,
                               initvals=self.x0)
        except Exception as exc:  # noqa: BLE001  (counted; the last plan's next stage is applied)
            self.last_error = f"{type(exc).__name__}: {exc}"
            x = None
        self.solve_time += time.perf_counter() - t0
        self.solves += 1
        if x is None or not np.all(np.isfinite(x)):
            self.qp_failures += 1
            self.v[:] = self.x0[n:2 * n] if N > 1 else self.x0[:n]
            return
        self.x0[:] = x
        self.v[:] = x[:n]
        np.maximum(x[nN:nN + n], 0.0, out=self.slack_q)
        np.maximum(x[nN + n:], 0.0, out=self.slack_qd)
        worst = max(float(self.slack_q.max()), float(self.slack_qd.max()))
        self.worst_slack = max(self.worst_slack, worst)
        if worst > _SLACK_TOL:
            self.slack_steps += 1

    def summary(self) -> dict:
        solves = max(self.solves, 1)
        return {"mpc_solver": self.solver, "mpc_solves": int(self.solves), "mpc_qp_failures": int(self.qp_failures),
                "mpc_slack_steps": int(self.slack_steps), "mpc_worst_slack": float(self.worst_slack),
                "mpc_mean_solve_time_us": 1e6 * self.solve_time / solves}


class MPCParams(StrictModel):
    kind: Literal["mpc"] = "mpc"
    #: blf-mujoco tune: the velocity and input weights as multiples of the base table's (w_q fixes
    #: the scale)
    TUNABLE: ClassVar[dict[str, Tunable]] = {"w_qd": Tunable(0.01, 100.0, relative=True),
                                             "w_v": Tunable(0.001, 1000.0, relative=True)}
    horizon: int = Field(default=5, ge=1, le=100)  # stages N
    stage: PositiveFloat = 0.08  # s, stage length T (a multiple of the control period)
    w_q: PosPerJoint = 1.0  # 1/rad^2, position tracking weight
    w_qd: PosPerJoint = 0.08  # s^2/rad^2, velocity tracking weight
    w_v: PosPerJoint = 0.0016  # s^4/rad^2, weight on v - y_d''
    rho: PositiveFloat = 1e6  # quadratic slack weight (per rad^2 or (rad/s)^2)
    rho_l1: NonNegativeFloat = 1e6  # linear slack weight (exact penalty)
    margin: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.02  # fraction of b1, b2 held in reserve
    solve_every: int = Field(default=1, ge=1)  # control periods per QP solve
    solver: Literal["daqp", "osqp", "proxqp"] = "daqp"  # through qpsolvers


@register_controller("mpc", MPCParams,
                     "linear MPC on the nominal model's feedback-linearised double integrator: soft q/q' box, "
                     "tau_d through M_n(q) as hard input bounds, a QP per period (daqp)")
def build_mpc(p: MPCParams, ctx: ControllerContext) -> MPCController:
    try:
        import qpsolvers
    except ImportError:
        raise ConfigValueError("controller.kind", "mpc needs the qpsolvers package (pip install qpsolvers daqp)") from None
    if p.solver not in qpsolvers.available_solvers:
        raise ConfigValueError("controller.solver", f"the QP solver {p.solver!r} is not installed")
    m = round(p.stage / ctx.dt)
    if m < 1 or abs(m * ctx.dt - p.stage) > 1e-9 * max(p.stage, 1.0):
        raise ConfigValueError("controller.stage", f"stage = {p.stage:g} s must be a whole number of control periods "
                                                   f"of {ctx.dt:g} s")
    return MPCController(ctx.n, ctx.dt, ctx.nominal, ctx.reference, ctx.q_center, ctx.b1, ctx.b2, ctx.tau_d,
                         p.horizon, m, p.w_q, p.w_qd, p.w_v, p.rho, p.rho_l1, p.margin, p.solve_every, p.solver,
                         qpsolvers.solve_qp)
