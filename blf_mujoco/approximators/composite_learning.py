"""Pan-Yu *composite learning* with interval excitation, for the LWNN (not in the paper; off by
default; docs/composite.md). Not to be confused with the Slotine-Li composite *adaptation* of
approximators/composite.py, which uses the instantaneous filtered prediction error.

Pan & Yu, "Composite learning from adaptive dynamic surface control", IEEE TAC 61(9), 2016, and
"Composite learning robot control with guaranteed parameter convergence", Automatica 89, 2018,
add to the Lyapunov update a prediction error built from an *integral* of the filtered regressor,
Q = int Phi_f Phi_f^T and N = int Phi_f y_f^T over a window, kept at the time t_e at which
sigma_min(Q) was largest so far (interval excitation, IE: Q(t_e) >= sigma I for some t_e is enough
for theta to converge, where persistent excitation would be needed without it):

    theta' = Proj(eta Psi xi^T - kappa (Q(t_e) theta - N(t_e)))                           (P1)

Here, per receptive field k of the LWNN (theta_k of shape (2n + 1) x n, eqs. 22-28), with the
filter H(s) = lambda_f / (s + lambda_f) of approximators/composite.py, y_f = q''_f - b_f of (C1)
(rad/s^2), and the filtered local regressor phi_f,k = H[phi_k] = [h, z_f - c_k h], h = H[1],
z_f = H[X_n] (one filter of 2n + 1 signals serves every field):

    Q_k(t) = int_0^t exp(-l (t - s)) l wbar_k(s) phi_f,k phi_f,k^T ds                    (P2)
    N_k(t) = int_0^t exp(-l (t - s)) l wbar_k(s) phi_f,k y_f^T ds                        (P3)
    t_e,k  = the time of the largest sigma_min(Q_k) so far; while it is 0, t_e,k = t          (P4)
    theta_k' = Proj(eta wbar_k phi_k xi^T - kappa (Q_k(t_e) theta_k - N_k(t_e)))         (P5)

Why this regression, and not the block diagonal of int Psi_f Psi_f^T with Psi_k = wbar_k phi_k:
the whole network's Q couples overlapping fields (its blocks Q_kj, j != k); keeping only its diagonal
blocks gives field k the fit y ~ wbar_k theta_k^T phi_k, biased where fields overlap (a constant f = c
gives theta_k,0 = int wbar c / int wbar^2 != c). (P2)-(P3) are each field's weighted local least
squares instead (the local models of LWPR, Schaal & Atkeson 1998): any f linear in X is fitted
exactly by every field (N_k = Q_k theta* for the re-centred linear map theta*), so f_hat = f, and
in general theta_k tends to Q_k(t_e)^-1 N_k(t_e), the local least-squares fit, in the directions
Q_k(t_e) excites. The weight is wbar_k of the current X (the filters blur the data over 1/lambda_f
seconds).

Why exponential forgetting (rate l, 1/s) for the window and not a sliding window of length tau_d:
a field is active only where X is, so most fields receive nothing most of the time. With
forgetting, an inactive field's (Q_k, N_k) only decays by a known factor: it is brought up to date
exactly, lazily, when the field is next active (one factor exp(-l dt (now - last))), so each step
costs only the active fields; a sliding window would need each field's history. The factor l in
(P2)-(P3) makes Q_k a weighted mean (dimensionless, at most wbar ||phi_f||^2), so kappa is in 1/s
and kappa sigma_min(Q_k) is field k's convergence rate. sigma_min(Q_k) cannot grow while k is
inactive (Q_k only decays), so checking (P4) on the active fields each step is exact at the
sampling rate; it is checked cheaply by a Cholesky factorisation of Q_k - sigma_k* I (positive
definite iff sigma_min(Q_k) > sigma_k*), and the eigenvalue itself (cyclic Jacobi) is computed only
when it passes.

Discretisation, per control period dt (a = exp(-lambda_f dt), g = exp(-l dt)): the filters as in
approximators/composite.py (the b and X of period k - 1 produce the velocity increment seen at k);
Q_k <- g^(k - last_k) Q_k + (1 - g) wbar_k phi_f,k phi_f,k^T (and N_k alike); the term of (P5) for
every field with a stored pair, as the step theta_k -= s_k (Q_k* theta_k - N_k*) with
s_k = dt kappa / (1 + dt kappa tr Q_k*), which is dt kappa to first order and keeps
s_k lambda_max(Q_k*) < 1 (the step never overshoots) for every kappa; then (29) on the active fields
and the projection (30) as a clip on both. The term of (P5) acts on every field with a stored pair
each step (its cost: (2n + 1)^2 n per such field), as (P1) is written.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import PositiveFloat, StrictModel


class CompositeLearningParams(StrictModel):
    """``[controller.approximator.composite_learning]``: Pan-Yu composite learning, (P1)-(P5)."""

    kappa: PositiveFloat  # 1/s, gain of the prediction-error term of (P5)
    bandwidth: PositiveFloat  # rad/s, lambda_f of the filters; bandwidth * dt <= 0.5
    forgetting: PositiveFloat  # 1/s, l of (P2)-(P3): the window is about 1/l seconds; forgetting * dt <= 0.5
    #: reported only: a field counts as interval-excited when sigma_min(Q_k(t_e)) >= ie_level (P4)
    ie_level: float = Field(default=1e-3, gt=0, lt=1)


def check(p: CompositeLearningParams | None, dt: float, key: str) -> None:
    """One-line errors for a composite_learning table the discrete scheme cannot honour."""
    if p is None:
        return
    for name, v in (("bandwidth", p.bandwidth), ("forgetting", p.forgetting)):
        if v * dt > 0.5:
            raise ConfigValueError(f"{key}.composite_learning.{name}",
                                   f"{name} * dt must be at most 0.5 (resolved by the control period); "
                                   f"{v:g} * {dt:g} s = {v * dt:g}")


class LearningState:
    """The states of (P1)-(P5) for a network of ``capacity`` fields, 2n + 1 = ``m`` rows, n outputs.

    The shared filters: ``a_f`` (q''_f), ``b_f``, ``qd_prev``, ``zf`` ([h, z_f], H of [1, X_n]).
    Per field: ``Q``, ``N`` (P2)-(P3) as of period ``stamp`` (-1: never active), the stored pair
    ``Qs``, ``Ns`` of (P4) with ``smin`` (its sigma_min) and ``trs`` (its trace); ``stored`` lists
    the fields with a stored pair (``state[1]`` of them); ``state[0]`` counts periods."""

    def __init__(self, p: CompositeLearningParams, capacity: int, m: int, n: int, dt: float):
        self.kappa = float(p.kappa)  # 1/s
        self.bandwidth = float(p.bandwidth)  # rad/s
        self.forgetting = float(p.forgetting)  # 1/s
        self.ie_level = float(p.ie_level)
        self.alpha = math.exp(-self.bandwidth * dt)
        self.inv_dt = 1.0 / dt  # 1/s
        self.dt_kappa = dt * self.kappa
        self.log_g = -self.forgetting * dt  # log of the per-period forgetting factor
        self.a_f, self.b_f, self.qd_prev = np.zeros(n), np.zeros(n), np.zeros(n)  # rad/s^2, rad/s^2, rad/s
        self.qd, self.b = np.zeros(n), np.zeros(n)  # this period's q' (rad/s) and M_n^-1 tau_a (rad/s^2)
        self.y = np.zeros(n)  # y_f = q''_f - b_f, rad/s^2
        self.zf = np.zeros(m)
        self.Q, self.Qs = np.zeros((capacity, m, m)), np.zeros((capacity, m, m))
        self.N, self.Ns = np.zeros((capacity, m, n)), np.zeros((capacity, m, n))  # rad/s^2
        self.smin, self.trs = np.zeros(capacity), np.zeros(capacity)
        self.stamp = np.full(capacity, -1, dtype=np.int64)
        self.stored = np.zeros(capacity, dtype=np.int64)
        self.state = np.zeros(2, dtype=np.int64)  # [periods seen, fields with a stored pair]
        self.phi_f = np.zeros(m)  # scratch
        self.work = np.zeros((2, m, m))  # scratch: the Cholesky factor and the Jacobi matrix
        self.tmp = np.zeros((m, n))  # scratch: Q* theta - N*

    def observe(self, qd: np.ndarray, b: np.ndarray) -> None:
        self.qd[:] = qd
        self.b[:] = b

    def excitation(self) -> np.ndarray:
        """sigma_min(Q_k(t_e)) of the fields with a stored pair (dimensionless, (P4))."""
        return self.smin[self.stored[: self.state[1]]].copy()

    def summary(self) -> dict:
        s = self.excitation()
        return {"composite_learning_kappa": self.kappa, "composite_learning_bandwidth": self.bandwidth,
                "composite_learning_forgetting": self.forgetting,
                "ie_fields_stored": int(len(s)),
                "ie_fields_excited": int(np.sum(s >= self.ie_level)),
                "ie_level": self.ie_level,
                "ie_sigma_min_max": float(s.max()) if len(s) else 0.0,
                "ie_sigma_min_median": float(np.median(s)) if len(s) else 0.0}


def learning_bytes(fields: int, m: int, n: int) -> int:
    """Bytes of a :class:`LearningState`'s per-field arrays (Q, Qs, N, Ns, smin, trs, stamp, stored)."""
    return 8 * fields * (2 * m * m + 2 * m * n + 4)
