"""Gaussian RBF network: the standard NN of BLF-NN manipulator designs (He, Chen & Yin, IEEE
Trans. Cybern. 46, 2016), as the comparison for the locally weighted NN of sect. 3.2.

    S_k(X)   = exp(-||x - c_k||^2 / b^2),   x = (X - offset) / scale (normalised input)
    f_hat(X) = W^T S(X)                      W is N x n (one weight per neuron and output)
    W'       = Gamma (S(X) xi^T - sigma W)   (Lyapunov update driven by xi, with sigma-modification)

The update follows from the same Lyapunov argument as (29): with f - f_hat = (W* - W)^T S + eps,
the term xi^T (W* - W)^T S of V' is cancelled by -tr((W* - W)^T Gamma^-1 W'). sigma > 0 adds the
leakage of He et al. (bounded W without a projection, at the price of a bias towards 0). With
``c_w`` set, every entry of W is projected onto [-c_w, c_w] as the LWNN's (30) does (Euler step,
then clip), which also gives f_hat an a-priori bound |f_hat_j| <= c_w sum_k S_k(X) (used by the
feasibility check). The discrete update is one Euler step per control period.

Centres lie on a full grid over the normalised box [-1, 1]^(2n), are given explicitly, or are
allocated online as the LWNN's are (``layout = "online"``): a neuron is placed at the current
normalised X when no allocated neuron has S_k(X) > s_gen and capacity is left. Its weights start
at 0, so f_hat is continuous at the allocation. This is what makes the RBF network usable on 6-
and 7-DOF arms, where a grid of 3^(2n) neurons is not.

Unlike the LWNN, every neuron is non-zero everywhere: each step evaluates and updates all
allocated neurons.

With ``composite`` set, the update gains the prediction-error term of Slotine-Li composite
adaptation (not in the paper; approximators/composite.py, (C1)-(C4), with Psi = S(X)), under the
same leakage and projection. ``sigma`` is the sigma-modification as an Euler step,
W <- (1 - dt Gamma sigma) W; ``leakage`` (approximators/leakage.py) is the sigma- or
e-modification (L1)-(L2) as the leakage's exact flow, W <- exp(-r) W, the same option as the
LWNN's; a network takes one of the two.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from blf_mujoco import kernels, resources
from blf_mujoco.approximators.base import Approximator
from blf_mujoco.approximators.composite import CompositeParams, PredictionFilter, check
from blf_mujoco.approximators.layouts import fixed_centers
from blf_mujoco.approximators.leakage import LeakageParams, leak_code
from blf_mujoco.approximators.registry import ApproximatorContext, register_approximator
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import NonNegativeFloat, PositiveFloat, StrictModel


class GaussianRBF(Approximator):
    """f_hat = W^T S(X) with Gaussian S_k and the Lyapunov update W' = Gamma (S xi^T - sigma W)."""

    def __init__(self, centers, n_out: int, width: float, gamma: float, sigma: float = 0.0,
                 c_w: float | None = None, offset=None, scale=None, capacity: int | None = None,
                 s_gen: float | None = None, n_in: int | None = None,
                 composite: CompositeParams | None = None, dt: float | None = None,
                 leakage: LeakageParams | None = None):
        centers = np.asarray(centers, dtype=float)
        if centers.size == 0:
            if n_in is None or s_gen is None:
                raise ValueError("an RBF network needs at least one centre, or online allocation")
            centers = centers.reshape(0, n_in)
        N, d = centers.shape
        self.capacity = int(capacity) if capacity is not None else N
        if self.capacity < max(N, 1):
            raise ValueError("capacity must hold the initial centres and at least one neuron")
        self.s_gen = s_gen  # online allocation threshold, or None (fixed centres)
        self.centers_buf = np.zeros((self.capacity, d))
        self.centers_buf[:N] = centers
        self.W_buf = np.zeros((self.capacity, n_out))
        self.nf = N
        self.n_in = d
        self.n_out = n_out
        self.width = float(width)  # b, normalised units
        if self.width <= 0:
            raise ValueError("width must be positive")
        self.gamma = float(gamma)  # Gamma (scalar gain)
        self.sigma = float(sigma)  # sigma-modification (Euler step)
        self.leak_kind, self.leak_sigma = leak_code(leakage)  # (L1)-(L2) of approximators/leakage.py
        if self.sigma and self.leak_kind:
            raise ValueError("sigma and leakage are two forms of one term: give one")
        self.c_w = None if c_w is None else float(c_w)  # projection bound, or none
        self.offset = np.zeros(d) if offset is None else np.asarray(offset, dtype=float)
        self.scale = np.ones(d) if scale is None else np.asarray(scale, dtype=float)
        self._inv_b2 = 1.0 / self.width**2
        self._x = np.zeros(d)
        self._diff_buf = np.zeros((self.capacity, d))
        self._S_buf = np.zeros(self.capacity)
        if composite is not None and dt is None:
            raise ValueError("composite adaptation needs the control period dt")
        self.composite = PredictionFilter(composite, n_out, dt) if composite is not None else None
        self._Sf_buf = np.zeros(self.capacity)  # filtered regressor H[S] (C2); 0 for a new neuron
        self._pred = np.zeros(n_out)
        self._views()

    def _views(self) -> None:
        N = self.nf
        self.centers = self.centers_buf[:N]  # (N, 2n), normalised units
        self.W = self.W_buf[:N]  # (N, n)
        self.S = self._S_buf[:N]  # S(X) at the last evaluated X
        self.S_f = self._Sf_buf[:N]
        self._diff = self._diff_buf[:N]

    def features(self, X: np.ndarray) -> np.ndarray:
        """S(X) (a copy), for all neurons."""
        self.evaluate(X, np.zeros(self.n_out))
        return self.S.copy()

    def evaluate(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.subtract(X, self.offset, out=self._x)
        self._x /= self.scale
        if self.s_gen is not None and self.nf < self.capacity:
            np.subtract(self._x, self.centers, out=self._diff)
            d2min = np.einsum("kd,kd->k", self._diff, self._diff).min() if self.nf else np.inf
            if np.exp(-d2min * self._inv_b2) <= self.s_gen:  # no neuron covers X: add one at X, W = 0
                self.centers_buf[self.nf] = self._x
                self.W_buf[self.nf] = 0.0
                self.nf += 1
                self._views()
        np.subtract(self._x, self.centers, out=self._diff)
        np.einsum("kd,kd->k", self._diff, self._diff, out=self.S)
        self.S *= -self._inv_b2
        np.exp(self.S, out=self.S)
        np.dot(self.S, self.W, out=out)
        return out

    def observe(self, qd: np.ndarray, b: np.ndarray) -> None:
        """Composite adaptation: the measured q' (rad/s) and b = M_n^-1 tau_a (rad/s^2) of this period."""
        self.composite.observe(qd, b)

    def update(self, xi: np.ndarray, dt: float) -> None:
        pf = self.composite
        if pf is not None:  # (C1), (C3) with the weights before this update
            kernels.prediction_accel(pf.qd, pf.qd_prev, pf.a_f, pf.alpha, pf.inv_dt, pf.state)
            np.dot(self.S_f, self.W, out=self._pred)
            np.subtract(pf.a_f, pf.b_f, out=pf.eps)
            pf.eps -= self._pred
            g_c = pf.dt_gain / (1.0 + float(np.dot(self.S_f, self.S_f)))
        g = dt * self.gamma
        if self.sigma:
            self.W *= 1.0 - g * self.sigma
        if self.leak_kind:
            self.W *= kernels.leak_factor(xi, self.leak_kind, g * self.leak_sigma)
        self.W += g * np.outer(self.S, xi)
        if pf is not None:  # (C4), then the filters (C2) advance with this period's b and S
            self.W += g_c * np.outer(self.S_f, pf.eps)
            pf.b_f *= pf.alpha
            pf.b_f += (1.0 - pf.alpha) * pf.b
            self.S_f *= pf.alpha
            self.S_f += (1.0 - pf.alpha) * self.S
            pf.state[0] += 1
        if self.c_w is not None:
            np.clip(self.W, -self.c_w, self.c_w, out=self.W)

    def parameters(self) -> np.ndarray:
        """W of every neuron (capacity x n; unallocated neurons are 0), for the per-period change."""
        return self.W_buf

    def output_bound(self, X: np.ndarray) -> np.ndarray | None:
        """c_w sum_k S_k(X): a bound on |f_hat_j(X)| for every W the projected update can reach, for
        X of shape (..., 2n); result (..., n). None without projection (W has no a-priori bound)."""
        if self.c_w is None:
            return None
        x = (np.asarray(X, dtype=float) - self.offset) / self.scale
        lead = x.shape[:-1]
        x = x.reshape(-1, self.n_in)
        total = np.zeros(len(x))
        # In chunks of rows: a (rows, N, 2n) difference at a time, at most OUTPUT_BOUND_CHUNK entries.
        rows = max(1, OUTPUT_BOUND_CHUNK // max(1, self.nf * self.n_in))
        for r0 in range(0, len(x), rows):
            d2 = np.sum((x[r0:r0 + rows, None, :] - self.centers) ** 2, axis=-1)
            total[r0:r0 + rows] = self.c_w * np.sum(np.exp(-d2 * self._inv_b2), axis=-1)
        return np.repeat(total.reshape(lead)[..., None], self.n_out, axis=-1)

    @property
    def n_neurons(self) -> int:
        return self.nf

    def summary(self) -> dict:
        out = {"neurons": self.n_neurons,
               "max_abs_weight": float(np.abs(self.W).max()) if self.nf else 0.0}
        if self.c_w is not None:
            out["weights_at_bound_fraction"] = float(np.mean(np.abs(self.W) >= self.c_w))
        if self.composite is not None:
            out.update(self.composite.summary())
        return out


#: Entries of the largest temporary array of :meth:`GaussianRBF.output_bound` (4e6: 32 MB).
OUTPUT_BOUND_CHUNK = 4_000_000


def rbf_bytes(neurons: int, n_in: int, n_out: int) -> int:
    """Bytes of the arrays a :class:`GaussianRBF` of ``neurons`` neurons allocates (centres, W, the
    work arrays, the filtered regressor), with the copies of W that the per-period parameter change
    keeps and the outer product of each update."""
    return resources.WORD * neurons * (2 * n_in + 4 * n_out + 2)


# ---------------------------------------------------------------------------------- registration


class RBFParams(StrictModel):
    kind: Literal["rbf"] = "rbf"
    layout: Literal["grid", "explicit", "online"] = "grid"
    centers: list[list[float]] | None = None  # explicit layout: N x 2n, in (normalised) X units
    grid_points: int = Field(default=5, ge=2)  # grid layout: points per input dimension
    width: PositiveFloat | None = None  # b of exp(-||x - c||^2 / b^2); default: the grid spacing
    gamma: PositiveFloat = 100.0  # Gamma of the update law
    sigma: NonNegativeFloat = 0.0  # sigma-modification (leakage)
    c_w: PositiveFloat | None = None  # projection bound on every weight; none by default
    normalize: bool = True  # X -> (X - box centre) / box half-width
    capacity: int = Field(default=200, ge=1)  # online layout: most neurons allocated
    s_gen: float = Field(default=0.1, gt=0, lt=1)  # online layout: allocate where max S_k(X) <= s_gen
    composite: CompositeParams | None = None  # composite adaptation (Slotine-Li; not in the paper): docs/composite.md
    leakage: LeakageParams | None = None  # sigma- or e-modification (L1)-(L2) (not in the paper)


_KEY = "controller.approximator"


@register_approximator("rbf", RBFParams, "Gaussian RBF network (He, Chen & Yin 2016), fixed centres")
def build_rbf(p: RBFParams, ctx: ApproximatorContext) -> GaussianRBF:
    d = 2 * ctx.n
    set_ = p.model_fields_set
    for key, layout in (("grid_points", "grid"), ("capacity", "online"), ("s_gen", "online")):
        if key in set_ and p.layout != layout:
            raise ConfigValueError(f"{_KEY}.{key}", f"is used only with layout {layout!r}, not {p.layout!r}")
    if p.layout == "online":
        if p.centers is not None:
            raise ConfigValueError(f"{_KEY}.centers", "centers are only used with layout 'explicit'")
        centers = np.zeros((0, d))
    else:
        centers = fixed_centers(p.layout, p.grid_points, p.centers, d)
    if p.layout == "grid":
        width = p.width if p.width is not None else 2.0 / (p.grid_points - 1)
    else:
        if p.width is None:
            raise ConfigValueError(f"{_KEY}.width", f"layout {p.layout!r} needs width")
        width = p.width
    offset, scale = (ctx.x_offset, ctx.x_scale) if p.normalize else (None, None)
    online = p.layout == "online"
    check(p.composite, ctx.dt, _KEY)
    if p.leakage is not None and p.sigma > 0:
        raise ConfigValueError(f"{_KEY}.leakage", "sigma and leakage are two forms of one term: give one "
                                                  "(leakage = {kind = \"sigma\", sigma = ...} is the exact-flow form)")
    neurons = p.capacity if online else len(centers)
    key = {"online": "capacity", "grid": "grid_points"}.get(p.layout, "centers")
    resources.check_bytes(f"{_KEY}.{key}", rbf_bytes(neurons, d, ctx.n), f"{neurons} neurons on {d} inputs")
    return GaussianRBF(centers, ctx.n, width, p.gamma, p.sigma, p.c_w, offset=offset, scale=scale,
                       capacity=p.capacity if online else None, s_gen=p.s_gen if online else None,
                       n_in=d, composite=p.composite, dt=ctx.dt, leakage=p.leakage)
