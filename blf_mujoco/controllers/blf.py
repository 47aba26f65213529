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

e3 = tau - tau_r is a controller state (NOTES.md): the torque is the reference torque plus e3,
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
rounds to exactly 1.

e1 and e2 are not controller states: if the plant carries them onto their barriers the law is
undefined and :meth:`BLFController.compute` raises :class:`~blf_mujoco.errors.BarrierBreach`.

Initialisation (errata 4): ``e3_init = "zero"`` gives e3(0) = 0, tau(0) = tau_r(0), as (19)
implies; ``"tau_zero"`` gives tau(0) = 0, e3(0) = -tau_r(0), as the theorem assumes (which needs
|tau_r(0)| < k3).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from blf_mujoco.approximators import ApproximatorContext, approximator_kinds, get_approximator
from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import BarrierBreach, ConfigValueError
from blf_mujoco.reference import RefSample
from blf_mujoco.schema import PositiveFloat, PosPerJoint, StrictModel

_Z_MAX = 18.0  # tanh(18) = 1 - 4.6e-16 < 1 in double precision


class BLFController(Controller):
    def __init__(self, n, dt, nominal, approximator, lambda1, lambda2, lambda3, k1, k2, k3, e3_init="zero"):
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
        self._k1sq = self.k1**2
        self._k2sq = self.k2**2
        self._decay = np.exp(-self.lambda3 * self.dt)
        self._k3dt = self.k3 * self.dt
        z = lambda: np.zeros(n)  # noqa: E731
        # Signals, overwritten in place each step.
        self.e1, self.alpha1, self.e2, self.alpha1_dot = z(), z(), z(), z()
        self.xi, self.s, self.f_hat, self.tau_r = z(), z(), z(), z()
        self.e3 = z()  # e3 used for the torque of the current step
        self.minv_e3 = z()  # M^-1 e3 (rad/s^2), part of the effective estimate (NOTES obs. 2)
        self._e3_state = z()  # e3 for the next step
        self._X = np.zeros(2 * n)
        self._v, self._g1, self._g2, self._u, self._w = z(), z(), z(), z(), z()
        self.signals = {
            "e1": self.e1, "e2": self.e2, "e3": self.e3, "alpha1": self.alpha1, "xi": self.xi,
            "tau_r": self.tau_r, "f_hat": self.f_hat, "minv_e3": self.minv_e3,
        }
        self.barriers = {"e1": self.k1, "e2": self.k2, "e3": self.k3}

    # ------------------------------------------------------------------ helpers
    def _check(self, name: str, e: np.ndarray, k: np.ndarray) -> None:
        np.abs(e, out=self._w)
        if not (self._w < k).all():  # also catches NaN
            i = int(np.argmax(~(self._w < k)))
            raise BarrierBreach(name, i, float(e[i]), float(k[i]))

    def _reference_torque(self, q, qd, ref: RefSample) -> None:
        """e1, alpha1, e2, xi, s, f_hat and tau_r at the current instant (eqs. 6, 11-13, 28)."""
        np.subtract(q, ref.yd, out=self.e1)
        self._check("e1", self.e1, self.k1)
        np.multiply(self.lambda1, self.e1, out=self.alpha1)
        np.subtract(ref.yd_dot, self.alpha1, out=self.alpha1)  # (6)
        np.subtract(qd, self.alpha1, out=self.e2)
        self._check("e2", self.e2, self.k2)
        np.subtract(qd, ref.yd_dot, out=self.alpha1_dot)
        self.alpha1_dot *= self.lambda1
        np.subtract(ref.yd_ddot, self.alpha1_dot, out=self.alpha1_dot)
        # g2 = k2^2 - e2^2, g1 = k1^2 - e1^2
        np.multiply(self.e2, self.e2, out=self._g2)
        np.subtract(self._k2sq, self._g2, out=self._g2)
        np.multiply(self.e1, self.e1, out=self._g1)
        np.subtract(self._k1sq, self._g1, out=self._g1)
        np.divide(self.e2, self._g2, out=self.xi)  # (11)
        # s = xi/2 - alpha1' + g2 e1 / g1   (13)
        np.multiply(self._g2, self.e1, out=self.s)
        self.s /= self._g1
        self.s -= self.alpha1_dot
        self.s += 0.5 * self.xi
        self._X[: self.n] = q
        self._X[self.n:] = qd
        self.approximator.evaluate(self._X, self.f_hat)
        # v = -lambda2 e2 - f_hat - s ;  tau_r = M(q) v   (12)
        np.multiply(-self.lambda2, self.e2, out=self._v)
        self._v -= self.f_hat
        self._v -= self.s
        M = self.nominal.update(q)
        np.dot(M, self._v, out=self.tau_r)

    # ------------------------------------------------------------------ interface
    def reset(self, q, qd, ref: RefSample) -> None:
        self._reference_torque(q, qd, ref)
        if self.e3_init == "zero":
            self._e3_state.fill(0.0)
        else:  # tau(0) = 0
            np.negative(self.tau_r, out=self._e3_state)
            bad = np.abs(self._e3_state) >= self.k3
            if bad.any():
                i = int(np.argmax(bad))
                raise ConfigValueError(
                    "controller.e3_init",
                    f"'tau_zero' needs |tau_r(0)| < k3, but |tau_r(0)[{i}]| = "
                    f"{abs(self.tau_r[i]):.4g} N m >= k3 = {self.k3[i]:.4g}")

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        self._reference_torque(q, qd, ref)
        np.copyto(self.e3, self._e3_state)
        np.add(self.tau_r, self.e3, out=tau)  # (19)
        # Scoring signal: M^-1 e3 with the nominal model.
        self.nominal.solve(self.e3, self.minv_e3)
        # Advance e3 over one period (exact split of (19)); u = M^-1 xi.
        self.nominal.solve(self.xi, self._u)
        e3 = self._e3_state
        e3 *= self._decay
        np.divide(e3, self.k3, out=e3)
        np.arctanh(e3, out=e3)
        np.multiply(self._k3dt, self._u, out=self._u)
        e3 -= self._u
        np.clip(e3, -_Z_MAX, _Z_MAX, out=e3)
        np.tanh(e3, out=e3)
        e3 *= self.k3
        # Adapt f_hat (29)-(30).
        self.approximator.update(self.xi, self.dt)

    def summary(self) -> dict:
        return self.approximator.summary()


class BLFParams(StrictModel):
    kind: Literal["blf"] = "blf"
    lambda1: PosPerJoint  # 1/s, (6)
    lambda2: PositiveFloat  # 1/s, (12)
    lambda3: PositiveFloat  # 1/s, (19)
    k1: PosPerJoint  # rad, barrier on e1, (4)
    k2: PosPerJoint  # rad/s, barrier on e2, (9)
    k3: PosPerJoint  # N m, barrier on e3, (16)
    e3_init: Literal["zero", "tau_zero"] = "zero"  # errata 4
    approximator: dict[str, Any] = Field(default_factory=lambda: {"kind": "none"})


@register_controller("blf", BLFParams, "BLF backstepping of eqs. (6)-(19) with an approximator for f")
def build_blf(p: BLFParams, ctx: ControllerContext) -> BLFController:
    approx = build_approximator(p.approximator, ctx)
    return BLFController(ctx.n, ctx.dt, ctx.nominal, approx, p.lambda1, p.lambda2, p.lambda3,
                         p.k1, p.k2, p.k3, p.e3_init)


def build_approximator(table: dict[str, Any], ctx: ControllerContext):
    """Validate ``[controller.approximator]`` against its kind's parameter model and build it."""
    from blf_mujoco.scenario import validate_table  # local: scenario imports the controllers

    kind = table.get("kind")
    if kind not in approximator_kinds():
        raise ConfigValueError("controller.approximator.kind",
                               f"unknown approximator {kind!r}; known: {', '.join(approximator_kinds())}")
    entry = get_approximator(kind)
    params = validate_table(entry.params, table, "controller.approximator")
    actx = ApproximatorContext(
        n=ctx.n,
        x_offset=np.concatenate([ctx.q_center, np.zeros(ctx.n)]),
        x_scale=np.concatenate([ctx.b1, ctx.b2]),
        rng=ctx.rng,
    )
    return entry.build(params, actx)
