"""Low-complexity prescribed-performance control (kind ``ppc``; docs/rivals.md), after Bechlioulis &
Rovithakis, "A low-complexity global approximation-free control scheme with prescribed performance
for unknown pure feedback systems", Automatica 50(4), 2014 (and IEEE TAC 53(9), 2008, for the
transformation), for an Euler-Lagrange arm as in Karayiannidis & Doulgeri, Robotics and Autonomous
Systems 60(2), 2012.

Per joint (elementwise), with exponential performance funnels

    rho_j(t) = (rho_j0 - rho_j_inf) exp(-l_j t) + rho_j_inf                  (j = 1: rad, 2: rad/s)
    T(x) = ln((1 + x) / (1 - x))                                            (|x| < 1)

    e1 = q - y_d,         xi1 = e1 / rho1,   eps1 = T(xi1)
    alpha1 = y_d' - k1 eps1                                                  (k1 rad/s)
    e2 = q' - alpha1,     xi2 = e2 / rho2,   eps2 = T(xi2)
    tau = -k2 eps2 + G_n(q)                                                  (k2 N m)

The law is model-free except for the optional gravity compensation G_n of the controller's
nominal model (``gravity``, on by default; the papers have none). y_d' in alpha1 is a feedforward
(the 2014 paper's alpha1 = -k1 eps1 acts on q' directly; with y_d' = 0 they coincide). While
|xi1| < 1 and |xi2| < 1, |e1(t)| < rho1(t): the funnel is the prescribed performance. Where xi
reaches +-1 the law is undefined (a breakdown, :class:`~blf_mujoco.errors.BarrierBreach`); at
t = 0 that is an initial error outside the funnel (outside its domain, like the BLF's barriers).
Its fallback (``sim.on_breakdown = "continue"``) holds xi at ``breakdown_hold`` of the funnel.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import BarrierBreach, ConfigValueError
from blf_mujoco.references import RefSample
from blf_mujoco.schema import PosPerJoint, StrictModel, Tunable


class PPCController(Controller):
    def __init__(self, n, nominal, rho1_0, rho1_inf, l1, rho2_0, rho2_inf, l2, k1, k2, gravity, breakdown_hold):
        self.n = n
        self.nominal = nominal
        arr = lambda v: np.asarray(v, dtype=float).copy()  # noqa: E731
        self.rho1_0, self.rho1_inf, self.l1 = arr(rho1_0), arr(rho1_inf), arr(l1)  # rad, rad, 1/s
        self.rho2_0, self.rho2_inf, self.l2 = arr(rho2_0), arr(rho2_inf), arr(l2)  # rad/s, rad/s, 1/s
        self.k1 = arr(k1)  # rad/s
        self.k2 = arr(k2)  # N m
        self.gravity = bool(gravity)
        self.breakdown_hold = float(breakdown_hold)
        z = lambda: np.zeros(n)  # noqa: E731
        self.e1, self.xi1, self.rho1 = z(), z(), z()
        self.e2, self.xi2, self.rho2 = z(), z(), z()
        self.eps1, self.eps2 = z(), z()
        self.alpha1, self.tau_g = z(), z()
        self.signals = {"e1": self.e1, "xi1": self.xi1, "rho1": self.rho1, "e2": self.e2, "xi2": self.xi2,
                        "rho2": self.rho2, "alpha1": self.alpha1}
        self.barriers = {"xi1": np.ones(n), "xi2": np.ones(n)}  # |e_j| < rho_j(t)
        self._tmp = z()

    @staticmethod
    def _funnel(t, r0, rinf, lam, out, tmp) -> None:
        np.multiply(lam, -t, out=tmp)
        np.exp(tmp, out=tmp)
        np.subtract(r0, rinf, out=out)
        out *= tmp
        out += rinf

    @staticmethod
    def _transform(xi, out) -> None:
        """T(xi) = ln((1 + xi) / (1 - xi)) = 2 artanh(xi)."""
        np.arctanh(xi, out=out)
        out *= 2.0

    def _check(self, xi, e, rho, name, hold) -> None:
        if hold:
            np.clip(xi, -hold, hold, out=xi)
            return
        worst = int(np.argmax(np.abs(xi)))
        if not abs(xi[worst]) < 1.0:  # nan too
            raise BarrierBreach(name, worst, float(e[worst]), float(rho[worst]))

    def _step(self, t, q, qd, ref: RefSample, tau, hold: float) -> None:
        self._funnel(t, self.rho1_0, self.rho1_inf, self.l1, self.rho1, self._tmp)
        self._funnel(t, self.rho2_0, self.rho2_inf, self.l2, self.rho2, self._tmp)
        np.subtract(q, ref.yd, out=self.e1)
        np.divide(self.e1, self.rho1, out=self.xi1)
        self._check(self.xi1, self.e1, self.rho1, "e1", hold)
        self._transform(self.xi1, self.eps1)
        np.multiply(self.k1, self.eps1, out=self.alpha1)
        np.subtract(ref.yd_dot, self.alpha1, out=self.alpha1)
        np.subtract(qd, self.alpha1, out=self.e2)
        np.divide(self.e2, self.rho2, out=self.xi2)
        self._check(self.xi2, self.e2, self.rho2, "e2", hold)
        self._transform(self.xi2, self.eps2)
        np.multiply(self.k2, self.eps2, out=tau)
        np.negative(tau, out=tau)
        if self.gravity:
            self.nominal.gravity(q, self.tau_g)
            tau += self.tau_g

    def reset(self, q, qd, ref: RefSample) -> None:
        self._step(0.0, q, qd, ref, self._tmp.copy(), 0.0)  # outside the funnel at t = 0: outside its domain

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        self._step(t, q, qd, ref, tau, 0.0)

    def fallback(self, t, q, qd, ref: RefSample, tau) -> None:
        """The law with xi1, xi2 held at +-breakdown_hold (where the funnel was left)."""
        self._step(t, q, qd, ref, tau, self.breakdown_hold)


class PPCParams(StrictModel):
    kind: Literal["ppc"] = "ppc"
    #: blf-mujoco tune: the two gains as multiples of the base table's, the funnels' decay rates
    TUNABLE: ClassVar[dict[str, Tunable]] = {"k1": Tunable(0.1, 10.0, relative=True),
                                             "k2": Tunable(0.1, 10.0, relative=True),
                                             "l1": Tunable(0.1, 10.0), "l2": Tunable(0.1, 10.0)}
    rho1_0: PosPerJoint  # rad, funnel of e1 at t = 0 (must contain e1(0))
    rho1_inf: PosPerJoint  # rad, its limit (<= rho1_0)
    l1: PosPerJoint = 1.0  # 1/s, its decay rate
    rho2_0: PosPerJoint  # rad/s, funnel of e2 at t = 0 (must contain e2(0))
    rho2_inf: PosPerJoint  # rad/s
    l2: PosPerJoint = 1.0  # 1/s
    k1: PosPerJoint  # rad/s, alpha1 = y_d' - k1 T(xi1)
    k2: PosPerJoint  # N m, tau = -k2 T(xi2) (+ G_n)
    gravity: bool = True  # add the nominal model's G(q) (not in the papers)
    breakdown_hold: float = Field(default=0.99, gt=0, lt=1)  # the fallback's held fraction of the funnel


@register_controller("ppc", PPCParams,
                     "low-complexity prescribed-performance control (Bechlioulis & Rovithakis 2014): "
                     "exponential funnels on e1 and the velocity error, tau = -k2 T(xi2) + G_n")
def build_ppc(p: PPCParams, ctx: ControllerContext) -> PPCController:
    for a, b in (("rho1_inf", "rho1_0"), ("rho2_inf", "rho2_0")):
        lo, hi = np.broadcast_to(getattr(p, a), (ctx.n,)), np.broadcast_to(getattr(p, b), (ctx.n,))
        bad = np.asarray(lo) > np.asarray(hi)
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigValueError(f"controller.{a}", f"{a}[{i}] = {lo[i]:g} exceeds {b}[{i}] = {hi[i]:g} "
                                                      f"(the funnel must not widen)")
    return PPCController(ctx.n, ctx.nominal, p.rho1_0, p.rho1_inf, p.l1, p.rho2_0, p.rho2_inf, p.l2, p.k1, p.k2,
                         p.gravity, p.breakdown_hold)
