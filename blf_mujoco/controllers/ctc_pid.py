"""Computed torque with integral action, torque saturation and anti-windup (kind ``ctc_pid``;
docs/rivals.md).

With e1 = q - y_d (rad), e1' = q' - y_d' (rad/s) and the integral z = int e1 dt (rad s), all from
the controller's nominal model (never the plant's):

    tau_u = M_n(q) (y_d'' - kd e1' - kp e1 - ki z) + bias_n(q, q') - passive_n(q, q')
    tau   = clip(tau_u, -tau_d, tau_d)

so that with an exact model and no saturation e1''' + kd e1'' + kp e1' + ki e1 = 0 per joint
(stable iff kd kp > ki, Routh-Hurwitz; checked when built). z is integrated once per period
(z <- z + dt e1) by conditional integration (clamping; Astrom & Hagglund 2006, Advanced PID
Control, sect. 3.5; Visioli 2006, Practical PID Control, ch. 3): joint i's integral is held
while its command is saturated and integrating would drive it further into saturation,

    hold_i = (tau_u,i > tau_d,i and e1_i < 0) or (tau_u,i < -tau_d,i and e1_i > 0)

(z_i enters tau_u,i through -M_ii ki z_i with M_ii > 0). ``anti_windup = "none"`` integrates always.
kp (1/s^2), kd (1/s), ki (1/s^3) per joint.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np

from blf_mujoco.controllers.base import Controller, ControllerContext, register_controller
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.references import RefSample
from blf_mujoco.schema import NonNegPerJoint, PosPerJoint, StrictModel, Tunable


class CTCPIDController(Controller):
    def __init__(self, n, dt, model, tau_d, kp, kd, ki, anti_windup: bool):
        self.n = n
        self.dt = float(dt)  # s
        self.model = model
        self.tau_d = np.asarray(tau_d, dtype=float).copy()  # N m
        self.kp = np.asarray(kp, dtype=float)  # 1/s^2
        self.kd = np.asarray(kd, dtype=float)  # 1/s
        self.ki = np.asarray(ki, dtype=float)  # 1/s^3
        self.anti_windup = bool(anti_windup)
        self.e1 = np.zeros(n)  # rad
        self.e1_dot = np.zeros(n)  # rad/s
        self.z = np.zeros(n)  # rad s, int e1 dt (the value used for this step's torque)
        self.tau_u = np.zeros(n)  # N m, the command before saturation
        self.hold = np.zeros(n)  # 1.0 where the integral was held this step
        self.signals = {"e1": self.e1, "e1_dot": self.e1_dot, "z": self.z, "tau_u": self.tau_u,
                        "hold": self.hold}
        self.barriers = {}
        self._acc = np.zeros(n)  # rad/s^2
        self._tmp = np.zeros(n)
        self._bias = np.zeros(n)
        self._passive = np.zeros(n)
        self._held = np.zeros(n, dtype=bool)
        self._b = np.zeros(n, dtype=bool)
        self._c = np.zeros(n, dtype=bool)
        self.held_steps = 0
        self.steps = 0

    def reset(self, q, qd, ref: RefSample) -> None:
        self.z.fill(0.0)
        self.held_steps = 0
        self.steps = 0

    def compute(self, t, q, qd, ref: RefSample, tau) -> None:
        np.subtract(q, ref.yd, out=self.e1)
        np.subtract(qd, ref.yd_dot, out=self.e1_dot)
        np.multiply(self.kp, self.e1, out=self._acc)
        np.multiply(self.kd, self.e1_dot, out=self._tmp)
        self._acc += self._tmp
        np.multiply(self.ki, self.z, out=self._tmp)
        self._acc += self._tmp
        np.subtract(ref.yd_ddot, self._acc, out=self._acc)
        M = self.model.dynamics(q, qd, self._bias, self._passive)
        np.dot(M, self._acc, out=self.tau_u)
        self.tau_u += self._bias
        self.tau_u -= self._passive
        np.clip(self.tau_u, -self.tau_d, self.tau_d, out=tau)
        # Conditional integration for the next step.
        held = self._held
        held.fill(False)
        if self.anti_windup:
            np.greater(self.tau_u, self.tau_d, out=held)
            np.less(self.e1, 0.0, out=self._b)
            held &= self._b
            np.less(self.tau_u, -self.tau_d, out=self._b)
            np.greater(self.e1, 0.0, out=self._c)
            self._b &= self._c
            held |= self._b
        self.hold[:] = held
        np.multiply(self.e1, self.dt, out=self._tmp)
        np.putmask(self._tmp, held, 0.0)
        self.z += self._tmp
        self.steps += 1
        self.held_steps += bool(held.any())

    def summary(self) -> dict:
        return {"integral_held_fraction": self.held_steps / max(self.steps, 1)}


class CTCPIDParams(StrictModel):
    kind: Literal["ctc_pid"] = "ctc_pid"
    #: blf-mujoco tune: the ctc ranges, and ki up to a triple pole at 50 rad/s (w^3 = 1.25e5 1/s^3)
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(1.0, 7500.0), "kd": Tunable(0.5, 250.0),
                                             "ki": Tunable(0.1, 1.25e5)}
    kp: PosPerJoint  # 1/s^2
    kd: PosPerJoint  # 1/s
    ki: NonNegPerJoint = 0.0  # 1/s^3
    anti_windup: Literal["conditional", "none"] = "conditional"  # conditional integration (clamping)


@register_controller("ctc_pid", CTCPIDParams,
                     "computed torque with integral action on the nominal model, torque saturated to tau_d, "
                     "conditional-integration anti-windup")
def build_ctc_pid(p: CTCPIDParams, ctx: ControllerContext) -> CTCPIDController:
    kp, kd, ki = (np.broadcast_to(np.asarray(v, float), (ctx.n,)) for v in (p.kp, p.kd, p.ki))
    bad = ki >= kd * kp
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigValueError("controller.ki", f"ki[{i}] = {ki[i]:.4g} must be below kd kp = {kd[i] * kp[i]:.4g} "
                                                f"(e1''' + kd e1'' + kp e1' + ki e1 = 0 is unstable otherwise)")
    return CTCPIDController(ctx.n, ctx.dt, ctx.nominal, ctx.tau_d, kp, kd, ki, p.anti_windup == "conditional")
