"""The BLF backstepping controller of eqs. (6)-(19), for n joints.

Per joint i (all vectors length n, products elementwise unless M is involved):

    e1 = q - y_d
    alpha1 = y_d' - lambda1 e1                                                       (6)
    e2 = q' - alpha1
    alpha1' = y_d'' - lambda1 (q' - y_d')
    xi = e2 / (k2^2 - e2^2)                                                          (11)
    s = xi / 2 - alpha1' + (k2^2 - e2^2) e1 / (k1^2 - e1^2)                           (13)
    tau_r = M(q) (-lambda2 e2 - f_hat(q, q') - s)                                    (12)
    e3' = -lambda3 e3 - diag(k3^2 - e3^2) M(q)^-1 xi                                 (19)
    tau = tau_r + e3                                                                 (19)

e3 = tau - tau_r is a controller state (docs/errata.md#e4): the torque is the reference torque plus e3,
and e3 is integrated once per control period so that tau_r never has to be differentiated.
M(q) comes from the controller's nominal model; f_hat from its approximator (eq. 28), adapted by
the learning signal xi (eq. 29).

Discrete integration of e3. Over one control period dt, with u = M^-1 xi held, (19) is split into
its two parts and each is solved exactly (Lie splitting, first order in dt):

    decay:    e3 <- e3 exp(-lambda3 dt)                      (e3' = -lambda3 e3)
    barrier:  e3 <- k3 tanh(artanh(e3 / k3) - k3 u dt)       (e3' = -(k3^2 - e3^2) u)

Both maps send (-k3, k3) into itself for any u and dt, so |e3| < k3 holds after every update by
construction, however large xi is; a naive Euler step would cross the barrier once
k3^2 |u| dt > k3 - |e3|. The artanh argument is clipped to +-``_Z_MAX`` so that tanh never
rounds to exactly 1 (see ``kernels.blf_torque``).

e1 and e2 are not controller states: if the plant carries them onto their barriers the law is
undefined and :meth:`BLFController.compute` raises :class:`~blf_mujoco.errors.BarrierBreach`.

Barrier ablations (``barrier = {e1 = "quadratic", ...}``, not in the paper; docs/compare.md#barrier-ablations).
Each layer's BLF, V1 of (4) (read as a log, docs/errata.md#e1), Lambda1 of (9) and Lambda2 of (16),

    V_i = 1/2 log(k_i^2 / (k_i^2 - e_i^2))  =  e_i^2 / (2 k_i^2) + e_i^4 / (4 k_i^4) + ...

may be replaced by its first term, the quadratic V_i = e_i^2 / (2 k_i^2): the barrier moved to
infinity (k_i -> inf in the shape) with the curvature at e_i = 0, 1/k_i^2, kept, so the law's
small-signal gains are the same. Its derivative is
e_i e_i' / k_i^2 where the log's is e_i e_i' / D_i, D_i = k_i^2 - e_i^2, so the paper's Lyapunov
steps go through with D_i = k_i^2 in every factor:

    (5), (7):  V1' = sum -lambda1 e1^2 / D1 + e1 e2 / D1
    (11):      xi = e2 / D2
    (13):      s = xi / 2 - alpha1' + D2 e1 / D1   (its last term cancels e1 e2 / D1 in (14))
    (18):      eta = e3 / D3
    (19):      e3' = -lambda3 e3 - diag(D3) M^-1 xi   (cancels xi^T M^-1 e3 of (14) in (20))

and (20) holds with the same D_i. A quadratic layer has no barrier: nothing keeps |e_i| < k_i,
the law is defined for every e_i (no breakdown on that layer, nothing held by the fallback), and
``barriers`` does not name it. For e3 the barrier map of the split becomes the exact solution of
e3' = -k3^2 u: e3 <- e3 - k3^2 u dt (after the same exact decay). All three quadratic is plain
backstepping with the gains of the BLF law at e = 0.

Initialisation (docs/errata.md#e4): ``e3_init = "zero"`` gives e3(0) = 0, tau(0) = tau_r(0), as (19)
implies; ``"tau_zero"`` gives tau(0) = 0, e3(0) = -tau_r(0), as the theorem assumes (which needs
|tau_r(0)| < k3).
"""

from __future__ import annotations

import time
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from blf_mujoco import kernels, views
from blf_mujoco.approximators import APPROXIMATORS, ApproximatorContext, ApproximatorTable
from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import BarrierBreach, ConfigValueError
from blf_mujoco.references import RefSample
from blf_mujoco.schema import PositiveFloat, PosPerJoint, StrictModel, Tunable


class BLFController(Controller):
    """The BLF law for n joints; per-step arithmetic in :mod:`blf_mujoco.kernels`."""

    #: Recorded signals, in the order of the rows of ``signal_table``.
    SIGNALS = ("e1", "e2", "e3", "alpha1", "xi", "tau_r", "f_hat", "minv_e3", "minv_tau")

    def __init__(self, n, dt, nominal, approximator, lambda1, lambda2, lambda3, k1, k2, k3, e3_init="zero",
                 tau_d=None, anti_windup=False, breakdown_hold=0.99, on_breakdown="stop", barrier=None):
        self.n = n
        self.dt = float(dt)  # s
        self.nominal = nominal
        self.approximator = approximator
        self.lambda1 = np.asarray(lambda1, dtype=float)  # 1/s
        self.lambda2 = float(lambda2)  # 1/s
        self.lambda3 = float(lambda3)  # 1/s
        self.k1 = np.asarray(k1, dtype=float)  # rad
        self.k2 = np.asarray(k2, dtype=float)  # rad/s
        self.k3 = np.asarray(k3, dtype=float)  # N m
        self.e3_init = e3_init
        #: the fallback's held fraction of the barriers where the law is undefined (:meth:`fallback`)
        self.breakdown_hold = float(breakdown_hold)
        #: "continue": the compiled law runs its fallback itself; "stop": a barrier reached stops the run
        self.on_breakdown = on_breakdown
        #: the layers (e1, e2, e3) whose barrier is the quadratic V_i = e_i^2 / (2 k_i^2) (module docstring)
        self.barrier = dict(BARRIER_DEFAULT if barrier is None else barrier)
        if set(self.barrier) != set(LAYERS) or not set(self.barrier.values()) <= set(BARRIER_KINDS):
            raise ConfigValueError("controller.barrier", f"expected {{e1, e2, e3}} each one of "
                                   f"{', '.join(BARRIER_KINDS)}; got {self.barrier!r}")
        self.quadratic = np.array([self.barrier[k] == "quadratic" for k in LAYERS], dtype=np.bool_)
        self._quad3 = bool(self.quadratic[2])  # the e3 layer's flag, read once (no per-step indexing)
        self.decay = float(np.exp(-self.lambda3 * self.dt))  # exact decay of e3 over one period
        self.k3dt = self.k3 * self.dt
        z = lambda: np.zeros(n)  # noqa: E731
        # Signals, overwritten in place each step: the rows of one table (the compiled loop
        # records the table as it is).
        self.signal_table = np.zeros((len(self.SIGNALS), n))
        for name, row in zip(self.SIGNALS, self.signal_table):
            object.__setattr__(self, name, row)
        # e3: the e3 used for the torque of the current step; minv_e3 = M^-1 e3 (rad/s^2), part of
        # the effective estimate (docs/errata.md#o2).
        self.alpha1_dot, self.s = z(), z()
        self.e3_state = z()  # e3 for the next step
        self.X = np.zeros(2 * n)
        self.v, self.u = z(), z()
        # Anti-windup (not in the paper): no update from the joints whose command the motor clamps.
        self.tau_d = np.full(n, np.inf) if tau_d is None else np.array(tau_d, dtype=float)  # N m, its own copy
        self.anti_windup = bool(anti_windup)
        self.xi_update = z()  # the learning signal the update gets
        # minv_tau = M_n^-1 tau_a (rad/s^2), tau_a the command clipped to +-tau_d: what the nominal
        # model says the torque does (composite learning predicts with it; the metrics score f_u with
        # it, docs/composite.md).
        self._tau_c = z()
        self._rhs3, self._sol3 = np.zeros((3, n)), np.zeros((3, n))  # one solve for u, minv_e3, minv_tau
        self._tau0 = z()
        self.nn_time_ns = 0  # time spent in the approximator (Python engine), for its share of a step
        self.signals = dict(zip(self.SIGNALS, self.signal_table))
        # the barriers the law keeps (a quadratic layer has none)
        self.barriers = {k: b for k, b in zip(LAYERS, (self.k1, self.k2, self.k3)) if self.barrier[k] == "log"}

    # ------------------------------------------------------------------ helpers
    def _errors(self, q, qd, ref: RefSample, hold: float = 0.0) -> None:
        code = kernels.blf_errors(q, qd, ref.yd, ref.yd_dot, ref.yd_ddot, self.lambda1, self.k1,
                                  self.k2, hold, self.quadratic, self.e1, self.alpha1, self.e2, self.alpha1_dot, self.xi,
                                  self.s, self.X)
        if code and hold == 0.0:  # the law is undefined here: record no value of another instant
            for signal in (self.f_hat, self.tau_r, self.e3, self.minv_e3, self.minv_tau):
                signal.fill(np.nan)
            raise breach_from_code(code, self)

    def _torque(self, q, tau) -> None:
        nm = self.nominal
        kernels.blf_torque(nm.model._address, nm.data._address, nm.data.qpos, nm.M, q, self.e2,
                           self.s, self.f_hat, self.lambda2, self.v, self.tau_r, self.e3_state,
                           self.e3, tau, self.xi, self.minv_e3, self.u, self.k3, self.decay,
                           self.k3dt, self._quad3, self.tau_d, self._tau_c, self.minv_tau, self._rhs3, self._sol3)

    # ------------------------------------------------------------------ interface
    def reset(self, q, qd, ref: RefSample) -> None:
        self._errors(q, qd, ref)
        self.approximator.evaluate(self.X, self.f_hat)
        self.e3_state.fill(0.0)
        saved = self.e3_state.copy()
        self._torque(q, self._tau0)  # tau_r(0); advances a scratch copy of e3
        self.e3_state[:] = saved
        if self.e3_init == "tau_zero":  # tau(0) = 0
            np.negative(self.tau_r, out=self.e3_state)
            bad = np.abs(self.e3_state) >= np.where(self.quadratic[2], np.inf, self.k3)
            if bad.any():
                i = int(np.argmax(bad))
                raise ConfigValueError(
                    "controller.e3_init",
                    f"'tau_zero' needs |tau_r(0)| < k3, but |tau_r(0)[{i}]| = "
                    f"{abs(self.tau_r[i]):.4g} N m >= k3 = {self.k3[i]:.4g}")

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        self._step(q, qd, ref, tau, 0.0)

    def fallback(self, t, q, qd, ref: RefSample, tau) -> None:
        """The declared fallback where the law is undefined (a barrier reached, docs/errata.md#e8):
        the same step with the barrier terms held at ``breakdown_hold`` times their barrier
        (:func:`blf_mujoco.kernels.blf_errors`); e3 stays inside its barrier by construction."""
        self._step(q, qd, ref, tau, self.breakdown_hold)

    def stop_reason(self, code: int, value: float | None = None) -> str:
        """Why the law was undefined, from a code of :func:`blf_mujoco.kernels.blf_errors` (and
        the error's value then; default: its value now)."""
        return str(breach_from_code(code, self, value))

    def _step(self, q, qd, ref: RefSample, tau, hold: float) -> None:
        self._errors(q, qd, ref, hold)  # (6), (11), (13)
        t0 = time.perf_counter_ns()
        self.approximator.evaluate(self.X, self.f_hat)  # (28)
        t1 = time.perf_counter_ns()
        self._torque(q, tau)  # (12), (19), and M_n^-1 tau_a
        t2 = time.perf_counter_ns()
        a = self.approximator
        if a.composite is not None:  # (C1)-(C2) of docs/composite.md: what the update predicts
            a.observe(qd, self.minv_tau)
        kernels.anti_windup(self.xi, tau, self.tau_d, self.anti_windup, self.xi_update)
        a.update(self.xi_update, self.dt)  # (29)-(30), or (C4) with composite learning
        self.nn_time_ns += t1 - t0 + time.perf_counter_ns() - t2

    def summary(self) -> dict:
        return self.approximator.summary()

    def compiled_form(self):
        """(BLFLaw, NominalView, NNView, signal table) for the compiled loop, or None where the
        approximator has no compiled form (:meth:`compiled_view`)."""
        view = getattr(self.approximator, "compiled_view", None)
        nn = view(self.dt) if view is not None else None
        if nn is None:
            return None
        nm = self.nominal
        law = views.BLFLaw(lambda1=self.lambda1, k1=self.k1, k2=self.k2, k3=self.k3, lambda2=self.lambda2,
                          decay=self.decay, k3dt=self.k3dt, e1=self.e1, alpha1=self.alpha1, e2=self.e2,
                          alpha1_dot=self.alpha1_dot, xi=self.xi, s=self.s, X=self.X, v=self.v,
                          tau_r=self.tau_r, e3_state=self.e3_state, e3=self.e3, minv_e3=self.minv_e3,
                          u=self.u, f_hat=self.f_hat, tau_d=self.tau_d, anti_windup=self.anti_windup,
                          xi_update=self.xi_update, minv_tau=self.minv_tau, tau_c=self._tau_c,
                          rhs3=self._rhs3, sol3=self._sol3,
                          hold=self.breakdown_hold if self.on_breakdown == "continue" else 0.0,
                          quadratic=self.quadratic)
        nom = views.NominalView(m=nm.model._address, d=nm.data._address, qpos=nm.data.qpos, M=nm.M)
        return law, nom, nn, self.signal_table


def breach_from_code(code: int, c: BLFController, value: float | None = None) -> BarrierBreach:
    """The BarrierBreach for a non-zero code of :func:`blf_mujoco.kernels.blf_errors`."""
    n = c.n
    m = c.nominal.model  # the arm's joint names are the compiled model's (joint i drives dof i)
    if code <= n:
        i = code - 1
        return BarrierBreach("e1", i, float(c.e1[i] if value is None else value), float(c.k1[i]),
                             m.joint(int(m.dof_jntid[i])).name)
    i = code - 1 - n
    return BarrierBreach("e2", i, float(c.e2[i] if value is None else value), float(c.k2[i]),
                         m.joint(int(m.dof_jntid[i])).name)


#: The three layers of the law, and what each one's Lyapunov function may be (module docstring).
LAYERS = ("e1", "e2", "e3")
BARRIER_KINDS = ("log", "quadratic")
BARRIER_DEFAULT = {"e1": "log", "e2": "log", "e3": "log"}


class BarrierParams(StrictModel):
    """``[controller.barrier]``: each layer's Lyapunov function, the paper's log barrier (default)
    or the quadratic e_i^2 / (2 k_i^2) (an ablation: no barrier on that layer)."""

    e1: Literal["log", "quadratic"] = "log"  # V1 of (4)
    e2: Literal["log", "quadratic"] = "log"  # Lambda1 of (9)
    e3: Literal["log", "quadratic"] = "log"  # Lambda2 of (16)


class BLFParams(StrictModel):
    kind: Literal["blf"] = "blf"
    #: blf-mujoco tune: the three rates and the torque barrier as multiples of the base table's; the
    #: barriers k1, k2 come from the constraint box (docs/errata.md) and are not searched
    TUNABLE: ClassVar[dict[str, Tunable]] = {"lambda1": Tunable(0.25, 4.0, relative=True),
                                             "lambda2": Tunable(0.25, 4.0, relative=True),
                                             "lambda3": Tunable(0.25, 4.0, relative=True),
                                             "k3": Tunable(0.25, 4.0, relative=True)}
    lambda1: PosPerJoint  # 1/s, (6)
    lambda2: PositiveFloat  # 1/s, (12)
    lambda3: PositiveFloat  # 1/s, (19)
    k1: PosPerJoint  # rad, barrier on e1, (4)
    k2: PosPerJoint  # rad/s, barrier on e2, (9)
    k3: PosPerJoint  # N m, barrier on e3, (16)
    e3_init: Literal["zero", "tau_zero"] = "zero"  # docs/errata.md#e4
    #: not in the paper: the approximator learns nothing from a joint whose commanded torque is
    #: beyond tau_d (the motor clamps it), so f_hat does not wind up while saturated
    anti_windup: bool = False
    #: not in the paper: where a barrier is reached and the run goes on (sim.on_breakdown =
    #: "continue"), the barrier terms are evaluated at this fraction of their barrier (docs/errata.md#e8)
    breakdown_hold: float = Field(default=0.99, gt=0, lt=1)
    #: not in the paper: a layer's log barrier replaced by the quadratic (the barrier ablations)
    barrier: BarrierParams = Field(default_factory=BarrierParams)
    approximator: ApproximatorTable = Field(default_factory=lambda: {"kind": "none"})


@register_controller("blf", BLFParams, "BLF backstepping of eqs. (6)-(19) with an approximator for f")
def build_blf(p: BLFParams, ctx: ControllerContext) -> BLFController:
    approx = build_approximator(p.approximator, ctx)
    return BLFController(ctx.n, ctx.dt, ctx.nominal, approx, p.lambda1, p.lambda2, p.lambda3,
                         p.k1, p.k2, p.k3, p.e3_init, tau_d=ctx.tau_d, anti_windup=p.anti_windup,
                         breakdown_hold=p.breakdown_hold, on_breakdown=ctx.on_breakdown,
                         barrier=p.barrier.model_dump())


def build_approximator(table: ApproximatorTable, ctx: ControllerContext):
    """Build ``[controller.approximator]``: validated when the scenario was loaded (a table given
    here as a dict, by a script, is validated now by the same registry)."""
    entry, params = APPROXIMATORS.validate(table, "controller.approximator")
    actx = ApproximatorContext(
        n=ctx.n,
        x_offset=np.concatenate([ctx.q_center, np.zeros(ctx.n)]),
        x_scale=np.concatenate([ctx.b1, ctx.b2]),
        rng=ctx.rng,
        dt=ctx.dt,
    )
    return APPROXIMATORS.check_built(entry.kind, entry.build(params, actx), "controller.approximator.kind")
