"""One instant of a reference, and the loop's instants: the bottom of :mod:`blf_mujoco.references`
(the checks and every kind import it; it imports nothing of the package)."""

from __future__ import annotations

import numpy as np


class RefSample:
    """y_d (rad), y_d' (rad/s), y_d'' (rad/s^2) at one instant, as length-n arrays."""

    __slots__ = ("yd", "yd_dot", "yd_ddot")

    def __init__(self, n: int):
        self.yd = np.zeros(n)
        self.yd_dot = np.zeros(n)
        self.yd_ddot = np.zeros(n)


def block_times(k0: int, dt: float, rows: int) -> np.ndarray:
    """t = (k0 + i) dt, i = 0 .. rows - 1 (s): the loop's instants, one product per row."""
    return (k0 + np.arange(rows)) * dt
