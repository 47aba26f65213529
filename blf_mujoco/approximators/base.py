"""The interface of an online approximator f_hat(X) of the unknown dynamics f (rad/s^2)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Approximator(ABC):
    """f_hat: R^{2n} -> R^n, evaluated and adapted once per control step.

    :meth:`evaluate` must be called before :meth:`update` at the same X: the update reuses the
    weights and regressors computed there (eq. 29 uses w_bar_k(X) and phi_k(X) at the same X).
    """

    n_in: int
    n_out: int

    @abstractmethod
    def evaluate(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write f_hat(X) into ``out`` (shape (n_out,)) and return it."""

    @abstractmethod
    def update(self, xi: np.ndarray, dt: float) -> None:
        """Adapt with the Lyapunov learning signal xi (eq. 11) over ``dt`` seconds."""

    @property
    @abstractmethod
    def n_neurons(self) -> int:
        """Number of receptive fields / neurons currently allocated."""

    @property
    def n_active(self) -> int:
        """Neurons with a non-zero weight at the last evaluated X."""
        return self.n_neurons

    #: The state of a prediction-error update (Slotine-Li composite adaptation, approximators/
    #: composite.py, or Pan-Yu composite learning, approximators/composite_learning.py), or None: when set, the
    #: controller calls ``observe(qd, b)`` with the measured q' and b = M_n^-1 tau_a before each
    #: :meth:`update`.
    composite = None

    def parameters(self) -> np.ndarray | None:
        """The adapted parameters (an array the update writes in place), for the per-period
        parameter change; None where there are none."""
        return None

    def summary(self) -> dict:
        return {"neurons": self.n_neurons}
