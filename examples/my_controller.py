"""A controller from outside the package: PD whose torque is clipped to a fraction of tau_d.

    blf-mujoco run paper_one_link --plugin examples/my_controller.py \
        --set 'controller={kind="sat_pd", kp=50.0, kd=10.0}'
    # or by module and factory, with the module on the path (PYTHONPATH=examples) and allowed:
    #   --allow-import my_controller --set 'controller={kind="my_controller:build_sat_pd", kp=50.0, kd=10.0}'

Every parameter has a default, so ``compare --controllers sat_pd`` and a benchmark suite can name it by
its kind (examples/my_suite.toml). It sees only what a real controller could (the measured state and the reference) and writes its
torque into ``tau``; its recorded signals are arrays it overwrites in place (docs/extending.md).
"""

from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from blf_mujoco.controllers import Controller, ControllerContext, register_controller
from blf_mujoco.schema import NonNegPerJoint, PosPerJoint, StrictModel, Tunable


class SatPDParams(StrictModel):
    kind: Literal["sat_pd"] = "sat_pd"
    # defaults for every gain: compare and benchmark suites can then name it by its kind alone
    kp: PosPerJoint = 50.0  # N m/rad
    kd: NonNegPerJoint = 10.0  # N m s/rad
    fraction: float = Field(default=0.9, gt=0, le=1)  # of tau_d: the clip
    #: what ``blf-mujoco tune --controller sat_pd`` searches (docs/tuning.md): kp and kd as multiples of
    #: the table's, log-uniform
    TUNABLE: ClassVar[dict[str, Tunable]] = {"kp": Tunable(0.1, 10.0, relative=True),
                                             "kd": Tunable(0.1, 10.0, relative=True)}


class SaturatedPD(Controller):
    def __init__(self, n: int, kp, kd, limit):
        self.n = n
        self.kp = np.asarray(kp, float)  # N m/rad
        self.kd = np.asarray(kd, float)  # N m s/rad
        self.limit = np.asarray(limit, float)  # N m
        self.e1 = np.zeros(n)  # rad, q - y_d
        self.tau_pd = np.zeros(n)  # N m, before the clip
        self.signals = {"e1": self.e1, "tau_pd": self.tau_pd}  # recorded each step
        self.barriers = {}

    def reset(self, q, qd, ref) -> None:
        pass

    def compute(self, t, q, qd, ref, tau) -> None:
        np.subtract(q, ref.yd, out=self.e1)  # write into the signals: never rebind them
        np.multiply(self.kp, self.e1, out=self.tau_pd)
        self.tau_pd += self.kd * (qd - ref.yd_dot)
        np.negative(self.tau_pd, out=self.tau_pd)
        np.clip(self.tau_pd, -self.limit, self.limit, out=tau)


@register_controller("sat_pd", SatPDParams, "PD clipped to a fraction of tau_d (examples/my_controller.py)")
def build_sat_pd(p: SatPDParams, ctx: ControllerContext) -> SaturatedPD:
    return SaturatedPD(ctx.n, p.kp, p.kd, p.fraction * ctx.tau_d)
