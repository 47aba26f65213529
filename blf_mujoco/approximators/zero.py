"""f_hat = 0: no learning. With the BLF law this is the ablation that shows what the NN adds."""

from __future__ import annotations

from typing import Literal

import numpy as np

from blf_mujoco.approximators.base import Approximator
from blf_mujoco.approximators.registry import ApproximatorContext, register_approximator
from blf_mujoco.schema import StrictModel
from blf_mujoco.views import no_nn


class Zero(Approximator):
    def __init__(self, n: int):
        self.n_in = 2 * n
        self.n_out = n

    def evaluate(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        out.fill(0.0)
        return out

    def update(self, xi: np.ndarray, dt: float) -> None:
        pass

    def compiled_view(self, dt: float):
        """f_hat = 0 in the compiled loop."""
        return no_nn(self.n_out)

    @property
    def n_neurons(self) -> int:
        return 0


class ZeroParams(StrictModel):
    kind: Literal["none"] = "none"


@register_approximator("none", ZeroParams, "f_hat = 0 (no learning)")
def build_zero(params: ZeroParams, ctx: ApproximatorContext) -> Zero:
    return Zero(ctx.n)
