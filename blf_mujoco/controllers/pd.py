"""Baselines: PD control, and PD with gravity compensation from the controller's nominal model.

    pd:          tau = kp (y_d - q) + kd (y_d' - q')
    pd_gravity:  tau = kp (y_d - q) + kd (y_d' - q') + G_nominal(q)

kp (N m/rad) and kd (N m s/rad) are per joint (diagonal gains). G_nominal is the gravity force
of the controller's own model (``[nominal]``, which may be perturbed), never the plant's. Neither
law knows the constraints: the commanded torque is not limited by the controller (the plant's
motors clamp it to tau_d, and the metrics count the steps where the command exceeds tau_d), and
there is no barrier.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np

from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.references import RefSample
from blf_mujoco.schema import NonNegPerJoint, PosPerJoint, StrictModel, Tunable


class PDController(Controller):
    def __init__(self, n: int, kp, kd, nominal=None):
        self.n = n
        self.kp = np.asarray(kp, dtype=float)  # N m/rad
        self.kd = np.asarray(kd, dtype=float)  # N m s/rad
        self.nominal = nominal  # None: no gravity compensation
        self.e1 = np.zeros(n)  # rad, q - y_d
        self.e1_dot = np.zeros(n)  # rad/s, q' - y_d'
        self.tau_pd = np.zeros(n)  # N m, -kp e1 - kd e1'
        self.tau_g = np.zeros(n)  # N m, G_nominal(q) (0 without compensation)
        self.signals = {"e1": self.e1, "e1_dot": self.e1_dot, "tau_pd": self.tau_pd}
        if nominal is not None:
            self.signals["tau_g"] = self.tau_g
        self.barriers = {}

    def reset(self, q, qd, ref: RefSample) -> None:
        pass

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        np.subtract(q, ref.yd, out=self.e1)
        np.subtract(qd, ref.yd_dot, out=self.e1_dot)
        np.multiply(self.kp, self.e1, out=self.tau_pd)
        self.tau_pd += self.kd * self.e1_dot
        np.negative(self.tau_pd, out=self.tau_pd)
        if self.nominal is not None:
            self.nominal.gravity(q, self.tau_g)
        np.add(self.tau_pd, self.tau_g, out=tau)


class PDParams(StrictModel):
    kind: Literal["pd"] = "pd"
    #: blf-mujoco tune: kp and kd as multiples of the base table's (whose gains carry the arm's inertia)
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(0.05, 50.0, relative=True),
                                             "kd": Tunable(0.05, 50.0, relative=True)}
    kp: PosPerJoint  # N m/rad
    kd: NonNegPerJoint = 0.0  # N m s/rad


class PDGravityParams(StrictModel):
    kind: Literal["pd_gravity"] = "pd_gravity"
    #: blf-mujoco tune: kp and kd as multiples of the base table's (whose gains carry the arm's inertia)
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(0.05, 50.0, relative=True),
                                             "kd": Tunable(0.05, 50.0, relative=True)}
    kp: PosPerJoint  # N m/rad
    kd: NonNegPerJoint = 0.0  # N m s/rad


@register_controller("pd", PDParams, "PD on the tracking error, no model (baseline)")
def build_pd(p: PDParams, ctx: ControllerContext) -> PDController:
    return PDController(ctx.n, p.kp, p.kd)


@register_controller("pd_gravity", PDGravityParams,
                     "PD plus gravity compensation from the controller's nominal model (baseline)")
def build_pd_gravity(p: PDGravityParams, ctx: ControllerContext) -> PDController:
    return PDController(ctx.n, p.kp, p.kd, nominal=ctx.nominal)
