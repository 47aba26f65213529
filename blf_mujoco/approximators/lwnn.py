"""The locally weighted online NN of sect. 3.2, eqs. (21)-(30).

Receptive field k has centre c_k, radius mu_k and a local linear model theta_k of shape
(2n + 1) x n:

    w_k(X)   = (1 - (||X - c_k|| / mu_k)^2)^2   if ||X - c_k|| <= mu_k, else 0        (23)
    wbar_k   = w_k / sum_j w_j                                                         (24)
    phi_k(X) = [1, (X - c_k)]                                                          (22)
    f_hat(X) = sum_k wbar_k theta_k^T phi_k                                            (28)
    theta_k' = Proj(eta wbar_k phi_k xi^T)                                             (29)
    Proj: each entry of theta_k stops at -c_theta or +c_theta                          (30)

The projection (30) is elementwise, so Omega_k is the box |theta_k,ij| <= c_theta. The discrete
update is an Euler step followed by clipping to the box, which is exactly (30) for a step that
would leave it: an entry at the bound with an outward push stays at the bound.

Where no w_k is non-zero (X outside every field) wbar is 0/0; there f_hat is defined as 0 and
the update does nothing.

The input may be normalised: X_n = (X - offset) / scale, with scale the constraint box
(b1, b2) and offset its centre, so that a radius has the same meaning on every arm. The paper's
one-link arm has b1 = b2 = 1 and centre 0, where normalised and raw coordinates coincide.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from blf_mujoco.approximators.base import Approximator
from blf_mujoco.approximators.registry import ApproximatorContext, register_approximator
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import PositiveFloat, StrictModel


def paper13_centers() -> np.ndarray:
    """The 13 centres of sect. 4: the grid {-1, 0, 1}^2 plus (+-0.5, +-0.5)."""
    grid = [[a, b] for b in (1.0, 0.0, -1.0) for a in (-1.0, 0.0, 1.0)]
    extra = [[-0.5, 0.5], [0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]
    return np.array(grid + extra)


def grid_centers(dim: int, points: int, half_width: float = 1.0) -> np.ndarray:
    """A full grid of ``points`` per dimension over [-half_width, half_width]^dim."""
    axis = np.linspace(-half_width, half_width, points)
    mesh = np.meshgrid(*([axis] * dim), indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


class LocallyWeightedNN(Approximator):
    """Locally weighted NN with fixed centres (eqs. 21-30)."""

    def __init__(
        self,
        centers: np.ndarray,
        n_out: int,
        mu: float | np.ndarray,
        eta: float,
        c_theta: float,
        offset: np.ndarray | None = None,
        scale: np.ndarray | None = None,
    ):
        self.centers = np.array(centers, dtype=float)  # (N, 2n), normalised units
        N, d = self.centers.shape
        self.n_in = d
        self.n_out = n_out
        self.mu = np.broadcast_to(np.asarray(mu, dtype=float), (N,)).copy()  # radii mu_k
        if (self.mu <= 0).any():
            raise ValueError("mu must be positive")
        self._mu2 = self.mu**2
        self.eta = float(eta)  # learning rate of (29)
        self.c_theta = float(c_theta)  # projection bound of (30)
        self.offset = np.zeros(d) if offset is None else np.asarray(offset, dtype=float)
        self.scale = np.ones(d) if scale is None else np.asarray(scale, dtype=float)
        self.theta = np.zeros((N, d + 1, n_out))  # theta_k, (2n+1) x n each
        # Work arrays.
        self._x = np.zeros(d)
        self._diff = np.zeros((N, d))
        self._d2 = np.zeros(N)
        self._active = np.zeros(0, dtype=np.intp)
        self._wbar = np.zeros(0)
        self._phi = np.zeros((0, d + 1))

    # -------------------------------------------------------------- the maths
    def weights(self, X: np.ndarray) -> np.ndarray:
        """Normalised weights wbar_k(X) for all k (zeros where no field covers X)."""
        self.evaluate(X, np.zeros(self.n_out))
        out = np.zeros(len(self.centers))
        out[self._active] = self._wbar
        return out

    def evaluate(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.subtract(X, self.offset, out=self._x)
        self._x /= self.scale
        np.subtract(self._x, self.centers, out=self._diff)
        np.einsum("kd,kd->k", self._diff, self._diff, out=self._d2)
        active = np.flatnonzero(self._d2 < self._mu2)  # w_k > 0 strictly inside the radius
        self._active = active
        if active.size == 0:
            self._wbar = self._wbar[:0]
            out.fill(0.0)
            return out
        w = 1.0 - self._d2[active] / self._mu2[active]
        w *= w  # (23)
        w /= w.sum()  # wbar, (24)
        phi = np.empty((active.size, self.n_in + 1))
        phi[:, 0] = 1.0
        phi[:, 1:] = self._diff[active]  # (22)
        self._wbar = w
        self._phi = phi
        np.einsum("k,kij,ki->j", w, self.theta[active], phi, out=out)  # (28)
        return out

    def update(self, xi: np.ndarray, dt: float) -> None:
        active = self._active
        if active.size == 0:
            return
        # theta_k += dt * eta * wbar_k * phi_k xi^T, then Proj (30) as a clip to the box.
        step = (dt * self.eta) * self._wbar[:, None, None] * self._phi[:, :, None] * xi[None, None, :]
        th = self.theta[active] + step
        np.clip(th, -self.c_theta, self.c_theta, out=th)
        self.theta[active] = th

    @property
    def n_neurons(self) -> int:
        return len(self.centers)

    @property
    def n_active(self) -> int:
        return int(self._active.size)

    def summary(self) -> dict:
        return {
            "neurons": self.n_neurons,
            "theta_at_bound_fraction": float(np.mean(np.abs(self.theta) >= self.c_theta)),
        }


# ---------------------------------------------------------------------------------- registration


class LWNNParams(StrictModel):
    kind: Literal["lwnn"] = "lwnn"
    layout: Literal["paper13", "grid", "explicit"] = "grid"
    centers: list[list[float]] | None = None  # explicit layout: N x 2n, in (normalised) X units
    grid_points: int = Field(default=3, ge=2)  # grid layout: points per input dimension
    mu: PositiveFloat = 1.5  # radius of every receptive field, X units
    eta: PositiveFloat = 100.0  # learning rate of (29)
    c_theta: PositiveFloat = 0.5  # projection bound of (30)
    normalize: bool = True  # X -> (X - box centre) / box half-width


_KEY = "controller.approximator"


@register_approximator("lwnn", LWNNParams, "locally weighted NN of sect. 3.2, fixed centres")
def build_lwnn(p: LWNNParams, ctx: ApproximatorContext) -> LocallyWeightedNN:
    d = 2 * ctx.n
    if p.layout == "paper13":
        if ctx.n != 1:
            raise ConfigValueError(f"{_KEY}.layout", f"'paper13' is the one-link layout (2 inputs); "
                                                     f"this arm has {d} inputs")
        centers = paper13_centers()
    elif p.layout == "grid":
        if p.grid_points**d > 100_000:
            raise ConfigValueError(f"{_KEY}.grid_points", f"a grid of {p.grid_points}^{d} = "
                                   f"{p.grid_points**d} centres is too large")
        centers = grid_centers(d, p.grid_points)
    else:
        if p.centers is None:
            raise ConfigValueError(f"{_KEY}.centers", "layout 'explicit' needs centers")
        centers = np.asarray(p.centers, dtype=float)
        if centers.ndim != 2 or centers.shape[1] != d or len(centers) == 0:
            raise ConfigValueError(f"{_KEY}.centers", f"expected a non-empty list of rows of {d} "
                                   f"numbers ([q, q'] of this arm)")
    if p.layout != "explicit" and p.centers is not None:
        raise ConfigValueError(f"{_KEY}.centers", f"centers are only used with layout 'explicit', "
                               f"not {p.layout!r}")
    offset, scale = (ctx.x_offset, ctx.x_scale) if p.normalize else (None, None)
    return LocallyWeightedNN(centers, ctx.n, p.mu, p.eta, p.c_theta, offset=offset, scale=scale)
