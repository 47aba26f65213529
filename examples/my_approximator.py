"""An approximator from outside the package, for the BLF law: f_hat linear in [1, q, q'].

    f_hat(X) = W^T phi(X),  phi = [1, X_n],  X_n = (X - box centre) / box half-widths
    W' = eta phi xi^T, each entry clipped to +-c_w       (the paper's update (29)-(30), one field)

    blf-mujoco run paper_one_link_corrected --plugin examples/my_approximator.py \
        --set 'controller.approximator={kind="linear", eta=20.0, c_w=20.0}'

The BLF law calls evaluate() then update() once per control step (docs/extending.md); an
approximator without a compiled form runs in the Python control phase (sim.engine "auto").
"""

from typing import Literal

import numpy as np

from blf_mujoco.approximators import Approximator, ApproximatorContext, register_approximator
from blf_mujoco.schema import PositiveFloat, StrictModel


class LinearParams(StrictModel):
    kind: Literal["linear"] = "linear"
    eta: PositiveFloat = 20.0  # learning rate of (29)
    c_w: PositiveFloat = 20.0  # projection bound of (30)


class Linear(Approximator):
    def __init__(self, n: int, offset, scale, eta: float, c_w: float):
        self.n_in, self.n_out = 2 * n, n
        self.offset, self.scale = np.asarray(offset, float), np.asarray(scale, float)
        self.eta, self.c_w = eta, c_w
        self.W = np.zeros((2 * n + 1, n))  # (2n + 1) x n
        self.phi = np.ones(2 * n + 1)

    def evaluate(self, X, out):
        self.phi[1:] = (X - self.offset) / self.scale
        np.dot(self.phi, self.W, out=out)
        return out

    def update(self, xi, dt):
        self.W += (dt * self.eta) * np.outer(self.phi, xi)
        np.clip(self.W, -self.c_w, self.c_w, out=self.W)

    @property
    def n_neurons(self) -> int:
        return 1

    def summary(self) -> dict:
        return {"neurons": 1, "weights_at_bound_fraction": float(np.mean(np.abs(self.W) >= self.c_w))}


@register_approximator("linear", LinearParams, "f_hat linear in [1, q, q'] (examples/my_approximator.py)")
def build_linear(p: LinearParams, ctx: ApproximatorContext) -> Linear:
    return Linear(ctx.n, ctx.x_offset, ctx.x_scale, p.eta, p.c_w)
