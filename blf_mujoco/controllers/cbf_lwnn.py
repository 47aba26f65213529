"""A CBF-QP whose drift is the nominal drift plus a learned correction (kind ``cbf_lwnn``;
docs/rivals.md).

The filter of :mod:`blf_mujoco.controllers.cbf_qp` with

    q'' = f0(q, q') + d_hat(q, q') + A tau,     f0 = M_n^-1 (passive - bias),  A = M_n^-1

in every CBF condition and in the computed-torque nominal law (tau_nom = M_n (y_d'' - kd e1' -
kp e1 - d_hat) + bias - passive). d_hat is an online approximator of ``blf_mujoco.approximators``
(an LWNN by default, eq. 28 of the paper) adapted by the paper's own update (29)-(30), theta_k +=
dt eta w_bar_k phi_k sigma^T with the projection, where the learning signal sigma is the
filtered one-step prediction error of the model instead of the BLF's xi:

    eps_k = (q'_k - q'_{k-1}) / dt - (f0 + d_hat + A tau_a)_{k-1}          (rad/s^2)
    sigma_k = sigma_{k-1} + (1 - exp(-bandwidth dt)) (eps_k - sigma_{k-1})

(tau_a: the torque sent, inside +-tau_d). With this sigma the update is gradient descent on
|d - d_hat|^2 / 2, so d_hat learns what the nominal model gets wrong along the trajectory
(Slotine & Li 1991, Applied Nonlinear Control, sect. 8.8, prediction-error adaptation). The
regressors are those of X_k while eps_k is the error of step k-1: a lag of one control period.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from blf_mujoco.approximators import ApproximatorTable, as_table
from blf_mujoco.controllers.base import ControllerContext, register_controller
from blf_mujoco.controllers.cbf_qp import CBFQPController, CBFQPParams, build_filter
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import PositiveFloat

#: The default network: online receptive fields where the state goes (any arm size), a learning
#: rate for a signal in rad/s^2, and a projection bound that admits tens of rad/s^2.
DEFAULT_APPROXIMATOR = {"kind": "lwnn", "layout": "online", "mu": 0.5, "eta": 20.0, "c_theta": 100.0}


class LearnedDrift:
    """d_hat(q, q') and its update from the model's prediction error (module docstring)."""

    def __init__(self, n: int, dt: float, approximator, bandwidth: float):
        self.n = n
        self.dt = float(dt)  # s
        self.approximator = approximator
        self.beta = 1.0 - math.exp(-bandwidth * self.dt)  # exact first-order filter over one period
        self.X = np.zeros(2 * n)  # (q, q')
        self.d_hat = np.zeros(n)  # rad/s^2, recorded
        self.sigma = np.zeros(n)  # rad/s^2, filtered prediction error (the learning signal), recorded
        self._pred = np.zeros(n)  # rad/s^2, the predicted q'' of the last step
        self._qd_prev = np.zeros(n)
        self._eps = np.zeros(n)
        self._f0 = None
        self._have = False
        self.signals = {"d_hat": self.d_hat, "sigma": self.sigma}

    def reset(self) -> None:
        self.sigma.fill(0.0)
        self._have = False

    def estimate(self, q, qd, f0) -> None:
        """Adapt on the last step's prediction error, then f0 += d_hat(q, q') (in place)."""
        n = self.n
        self.X[:n] = q
        self.X[n:] = qd
        self.approximator.evaluate(self.X, self.d_hat)
        if self._have:
            np.subtract(qd, self._qd_prev, out=self._eps)
            self._eps /= self.dt
            self._eps -= self._pred
            self._eps -= self.sigma
            self._eps *= self.beta
            self.sigma += self._eps
            self.approximator.update(self.sigma, self.dt)  # (29)-(30), at the X just evaluated
        self._qd_prev[:] = qd
        f0 += self.d_hat
        self._f0 = f0

    def predict(self, a_tau) -> None:
        """Record the model's q'' for the torque sent (``a_tau`` = A tau_a)."""
        np.add(self._f0, a_tau, out=self._pred)
        self._have = True

    def summary(self) -> dict:
        return self.approximator.summary()


class CBFLWNNParams(CBFQPParams):
    """``[controller]`` of kind ``cbf_lwnn``: cbf_qp's keys plus the approximator of d_hat."""

    kind: Literal["cbf_lwnn"] = "cbf_lwnn"
    bandwidth: PositiveFloat = 50.0  # rad/s, the prediction-error filter
    approximator: ApproximatorTable = Field(default_factory=lambda: dict(DEFAULT_APPROXIMATOR))


@register_controller("cbf_lwnn", CBFLWNNParams,
                     "CBF-QP on the nominal drift plus an online LWNN's learned correction (prediction-"
                     "error update)")
def build_cbf_lwnn(p: CBFLWNNParams, ctx: ControllerContext) -> CBFQPController:
    from blf_mujoco.controllers.blf import build_approximator

    if p.bandwidth * ctx.dt > 1.0:
        raise ConfigValueError("controller.bandwidth", f"bandwidth * dt = {p.bandwidth * ctx.dt:.3g} must be at "
                                                       f"most 1 (a filter slower than the control period)")
    if as_table(p.approximator).get("composite") is not None:
        raise ConfigValueError("controller.approximator.composite", "cbf_lwnn learns from its own prediction "
                                                                    "error: composite adaptation is not used")
    if as_table(p.approximator).get("composite_learning") is not None:
        raise ConfigValueError("controller.approximator.composite_learning", "cbf_lwnn learns from its own "
                                                                             "prediction error: composite learning "
                                                                             "is not used")
    approx = build_approximator(p.approximator, ctx)
    return build_filter(p, ctx, learned=LearnedDrift(ctx.n, ctx.dt, approx, p.bandwidth))
