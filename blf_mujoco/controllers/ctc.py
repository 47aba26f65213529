"""Computed-torque control (inverse dynamics plus PD on the tracking error):

    tau = M(q) (y_d'' - kd (q' - y_d') - kp (q - y_d)) + C(q, q') q' + G(q) - passive(q, q')

with the model's bias forces C q' + G and passive forces (joint damping: -F q' in eq. 1), so that
with an exact model the closed loop is e1'' + kd e1' + kp e1 = 0 per joint.

Two kinds share this law and differ only in the model:

- ``ctc_oracle`` uses the plant's *exact* model (``ControllerContext.oracle``, compiled separately
  from the plant's own spec). No real controller has that: it is an ORACLE, an upper bound for
  comparisons, and it says so in its summary (``"oracle": True``) and in compare tables. Its model
  has the plant's masses and damping (``[plant]``) and follows the payload as it is picked up and
  dropped, but has nothing of what acts through constraint forces (Coulomb friction, contacts) and
  nothing of the ``[[disturbances]]``: "exact" means the plant's rigid-body model, not its every input.
- ``ctc`` uses the controller's nominal model (``[nominal]``, possibly perturbed): the model-based
  baseline a user with a model of the arm would write.

kp (1/s^2) and kd (1/s) are per joint. The commanded torque is not limited by the controller
(the plant's motors clamp it to tau_d); there is no barrier.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np

from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.references import RefSample
from blf_mujoco.schema import NonNegPerJoint, PosPerJoint, StrictModel, Tunable


class ComputedTorqueController(Controller):
    def __init__(self, n: int, model, kp, kd, oracle: bool):
        self.n = n
        self.model = model
        self.kp = np.asarray(kp, dtype=float)  # 1/s^2
        self.kd = np.asarray(kd, dtype=float)  # 1/s
        self.oracle = oracle
        self.e1 = np.zeros(n)  # rad, q - y_d
        self.e1_dot = np.zeros(n)  # rad/s
        self.qdd_cmd = np.zeros(n)  # rad/s^2, the commanded acceleration
        self.tau_ff = np.zeros(n)  # N m, bias - passive (what cancels the model's f)
        self._bias = np.zeros(n)
        self._passive = np.zeros(n)
        self.signals = {"e1": self.e1, "e1_dot": self.e1_dot, "qdd_cmd": self.qdd_cmd, "tau_ff": self.tau_ff}
        self.barriers = {}

    def reset(self, q, qd, ref: RefSample) -> None:
        pass

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        np.subtract(q, ref.yd, out=self.e1)
        np.subtract(qd, ref.yd_dot, out=self.e1_dot)
        np.multiply(self.kp, self.e1, out=self.qdd_cmd)
        self.qdd_cmd += self.kd * self.e1_dot
        np.subtract(ref.yd_ddot, self.qdd_cmd, out=self.qdd_cmd)
        M = self.model.dynamics(q, qd, self._bias, self._passive)
        np.subtract(self._bias, self._passive, out=self.tau_ff)
        np.dot(M, self.qdd_cmd, out=tau)
        tau += self.tau_ff

    def summary(self) -> dict:
        return {"oracle": self.oracle}


class CTCOracleParams(StrictModel):
    kind: Literal["ctc_oracle"] = "ctc_oracle"
    #: blf-mujoco tune: kp = w^2 and kd = 2 zeta w for w from 1 to 50 rad/s, zeta from 0.25 to 2.5
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(1.0, 2500.0), "kd": Tunable(0.5, 250.0)}
    kp: PosPerJoint  # 1/s^2
    kd: NonNegPerJoint = 0.0  # 1/s


class CTCParams(StrictModel):
    kind: Literal["ctc"] = "ctc"
    #: blf-mujoco tune: kp = w^2 and kd = 2 zeta w for w from 1 to 50 rad/s, zeta from 0.25 to 2.5
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(1.0, 2500.0), "kd": Tunable(0.5, 250.0)}
    kp: PosPerJoint  # 1/s^2
    kd: NonNegPerJoint = 0.0  # 1/s


@register_controller("ctc_oracle", CTCOracleParams,
                     "ORACLE computed torque with the plant's exact model (an upper bound only)", oracle=True)
def build_ctc_oracle(p: CTCOracleParams, ctx: ControllerContext) -> ComputedTorqueController:
    if ctx.oracle is None:
        raise ConfigValueError("controller.kind", "ctc_oracle needs the plant's exact model (ctx.oracle)")
    return ComputedTorqueController(ctx.n, ctx.oracle, p.kp, p.kd, oracle=True)


@register_controller("ctc", CTCParams, "computed torque with the controller's nominal model (baseline)")
def build_ctc(p: CTCParams, ctx: ControllerContext) -> ComputedTorqueController:
    return ComputedTorqueController(ctx.n, ctx.nominal, p.kp, p.kd, oracle=False)
