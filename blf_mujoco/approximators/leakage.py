"""Leakage of the approximator's update (not in the paper; an opt-in ablation, off by default).

Two classical robust modifications of a Lyapunov update law, here of the LWNN's (29) and the RBF
network's W' = Gamma S xi^T, with Psi the regressor (f_hat = theta^T Psi) and xi the learning
signal (11):

    sigma-modification  theta' = Proj(eta Psi xi^T - sigma eta theta)              (L1)
    e-modification      theta' = Proj(eta Psi xi^T - sigma eta ||xi|| theta)       (L2)

(L1) is Ioannou & Kokotovic's leakage ("Instability analysis and improvement of robustness of
adaptive control", Automatica 20(5), 1984; Ioannou & Sun, *Robust Adaptive Control*, 1996, sect.
8.4.1, eq. 8.4.4): it bounds theta without a projection but biases it towards 0 even where the
tracking error is 0. (L2) is Narendra & Annaswamy's e-modification ("A new adaptive law for robust
adaptation without persistent excitation", IEEE TAC 32(2), 1987, eq. 7), whose leakage vanishes
with the error: ||xi|| is the 2-norm of the learning signal the update gets (after anti-windup).

Discretisation, per control period dt (the gradient term is the Euler step of (29)): the leakage is
applied first as its exact flow over the period with xi held, theta <- exp(-r) theta with
r = dt eta sigma (L1) or dt eta sigma ||xi|| (L2), then the gradient step, then the projection (30)
as a clip. The factor exp(-r) lies in (0, 1] for every sigma and xi, so the step never overshoots
0 (no bound on sigma dt is needed) and never leaves the box |theta_ij| <= c_theta; with xi = 0 the
sigma-modification gives theta(t) = exp(-sigma eta t) theta(0) exactly. The leakage acts on every
allocated field or neuron (not only the active ones: (L1)-(L2) are written for the whole theta), so
it costs one multiply per parameter per step (kernels.lwnn_leak).
"""

from __future__ import annotations

from typing import Literal

from blf_mujoco.schema import PositiveFloat, StrictModel

#: The kernels' code of each kind (0: no leakage).
KIND_CODE = {"sigma": 1, "e": 2}


class LeakageParams(StrictModel):
    """``[controller.approximator.leakage]``: sigma- or e-modification, (L1)-(L2)."""

    kind: Literal["sigma", "e"]
    sigma: PositiveFloat  # sigma of (L1) (dimensionless: the leak rate is sigma eta, 1/s) or of (L2)


def leak_code(p: LeakageParams | None) -> tuple[int, float]:
    """(kernel code, sigma) of a leakage table; (0, 0.0) without one."""
    if p is None:
        return 0, 0.0
    return KIND_CODE[p.kind], float(p.sigma)
