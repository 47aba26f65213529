"""Box constraints with one sign rule: g(x) = |x - c| - b <= 0 is satisfied.

The paper's constraints (3) are |q_i| <= b1_i, |q'_i| <= b2_i, |tau_i| <= tau_d_i; its barriers
are |e1_i| < k1_i, |e2_i| < k2_i, |e3_i| < k3_i. Both kinds are :class:`BoxConstraint` s; the
difference is only that a barrier must hold strictly (the BLF is undefined on its boundary).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoxConstraint:
    """|x_i - center_i| <= bound_i for each joint i (``strict``: < instead of <=)."""

    name: str  # the signal it bounds, as in the time series ("q", "qd", "tau_cmd", "e1", ...)
    bound: np.ndarray
    center: np.ndarray | None = None
    strict: bool = False

    def g(self, x: np.ndarray) -> np.ndarray:
        """Constraint function, <= 0 where satisfied; x has shape (..., n)."""
        d = np.abs(x - self.center) if self.center is not None else np.abs(x)
        return d - self.bound

    def is_violated(self, x: np.ndarray) -> np.ndarray:
        g = self.g(x)
        bad = g >= 0 if self.strict else g > 0
        return bad | ~np.isfinite(g)

    def margin(self, x: np.ndarray) -> np.ndarray:
        """1 - |x - c| / b: 1 at the centre, 0 on the boundary, negative outside."""
        return -self.g(x) / self.bound

    def near_active(self, x: np.ndarray, tol: float = 0.05) -> np.ndarray:
        """Margin within ``tol`` of the boundary (still satisfied)."""
        m = self.margin(x)
        return (m >= 0) & (m < tol)
