"""Slotine-Li composite adaptation (Slotine & Li, "Composite adaptive control of robot manipulators",
Automatica 25(4), 1989; not in the paper; docs/composite.md): an instantaneous filtered
prediction-error term added to the
approximator's update, for the LWNN and the RBF network. The paper's update (29) stays the default.

The plant as the controller models it is q'' = f(X) + b, b = M_n(q)^-1 tau_a, with M_n the
controller's nominal mass matrix and tau_a the torque the motors apply (the command clipped to
+-tau_d, which the controller knows). Both sides are passed through the same stable first-order
filter H(s) = lambda_f / (s + lambda_f), so that no acceleration is measured:

    q''_f = H[q''] = lambda_f (q' - v_f),   v_f' = lambda_f (q' - v_f),   v_f(0) = q'(0)      (C1)
    b_f   = H[b],   Psi_f = H[Psi]          (Psi: the regressor, f_hat = theta^T Psi)           (C2)
    eps   = q''_f - b_f - theta^T Psi_f     (the filtered prediction error, rad/s^2)            (C3)
    theta' = Proj(eta Psi xi^T + gain Psi_f eps^T / (1 + ||Psi_f||^2))                          (C4)

(C4) is the paper's (29) plus a normalised gradient step on eps^2 / 2, under the same projection
(30). The normalisation bounds the new term for any regressor: over one control period dt the
prediction error along Psi_f shrinks by the factor 1 - gain dt ||Psi_f||^2 / (1 + ||Psi_f||^2),
which lies in (0, 1] when gain dt <= 1, the condition :func:`check` enforces. The learned f_hat is
then f_u = f + (M^-1 - M_n^-1) tau_a, the part of the acceleration the nominal model does not
explain; f_u = f when the nominal model is the plant's (docs/composite.md).

Discretisation, per control period k (dt s, a = exp(-lambda_f dt)): the filter of (C1) is applied
to the velocity increment, q''_f[k] = a q''_f[k-1] + (1 - a) (q'[k] - q'[k-1]) / dt, and the
filters of (C2) take the b and Psi of period k - 1 (the torque of period k - 1 produced the
velocity increment), so both sides of (C3) are filtered alike. All start at 0.
"""

from __future__ import annotations

import math

import numpy as np

from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import PositiveFloat, StrictModel

#: Filtered regressors of fields unvisited for this many filter time constants are dropped
#: (exp(-18) = 1.5e-8 of their last value; keeps the per-step cost on the fields recently visited).
FORGET_TIME_CONSTANTS = 18.0


class CompositeParams(StrictModel):
    """``[controller.approximator.composite]``: Slotine-Li composite adaptation (docs/composite.md)."""

    gain: PositiveFloat  # 1/s, gain of the prediction-error term of (C4); gain * dt <= 1
    bandwidth: PositiveFloat  # rad/s, lambda_f of the filter (C1)-(C2); bandwidth * dt <= 0.5


def check(p: CompositeParams | None, dt: float, key: str) -> None:
    """One-line errors for a composite table that the discrete update cannot honour."""
    if p is None:
        return
    if p.gain * dt > 1.0:
        raise ConfigValueError(f"{key}.composite.gain", f"gain * dt must be at most 1 (the normalised step then never "
                                                        f"overshoots, docs/composite.md); {p.gain:g} 1/s * {dt:g} s "
                                                        f"= {p.gain * dt:g}")
    if p.bandwidth * dt > 0.5:
        raise ConfigValueError(f"{key}.composite.bandwidth",
                               f"bandwidth * dt must be at most 0.5 (the filter must be resolved by the control "
                               f"period); {p.bandwidth:g} rad/s * {dt:g} s = {p.bandwidth * dt:g}")


class PredictionFilter:
    """The filter states of (C1)-(C3) shared by the composite LWNN and RBF network (n outputs).

    ``a_f`` holds q''_f, ``b_f`` the filtered b, ``qd_prev`` the last velocity, ``eps`` the last
    prediction error; ``b`` is the input of the current period (set by :meth:`observe`). The
    regressor's filter lives with each network (its shape is the network's)."""

    def __init__(self, p: CompositeParams, n: int, dt: float):
        self.gain = float(p.gain)  # 1/s
        self.bandwidth = float(p.bandwidth)  # rad/s
        self.alpha = math.exp(-self.bandwidth * dt)  # a of the discrete filter
        self.inv_dt = 1.0 / dt  # 1/s
        self.dt_gain = dt * self.gain
        self.horizon = int(math.ceil(FORGET_TIME_CONSTANTS / (self.bandwidth * dt)))  # periods
        self.a_f = np.zeros(n)  # rad/s^2
        self.b_f = np.zeros(n)  # rad/s^2
        self.qd_prev = np.zeros(n)  # rad/s
        self.qd = np.zeros(n)  # rad/s, the velocity of the current period
        self.b = np.zeros(n)  # rad/s^2, M_n^-1 tau_a of the current period
        self.eps = np.zeros(n)  # rad/s^2
        self.state = np.zeros(2, dtype=np.int64)  # [periods seen, live fields (LWNN)]

    def observe(self, qd: np.ndarray, b: np.ndarray) -> None:
        self.qd[:] = qd
        self.b[:] = b

    def summary(self) -> dict:
        return {"composite_gain": self.gain, "composite_bandwidth": self.bandwidth,
                "prediction_error_last": [float(v) for v in self.eps]}
