"""Reference trajectories y_d(t) with analytic first and second derivatives (Assumption 3).

Each reference writes into a preallocated :class:`RefSample` (no allocation per step) and reports
the bounds A_i >= |y_d,i| and Y_i >= |y_d,i'| that the feasibility condition (35) uses.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from blf_mujoco import kernels


class RefSample:
    """y_d (rad), y_d' (rad/s), y_d'' (rad/s^2) at one instant, as length-n arrays."""

    __slots__ = ("yd", "yd_dot", "yd_ddot")

    def __init__(self, n: int):
        self.yd = np.zeros(n)
        self.yd_dot = np.zeros(n)
        self.yd_ddot = np.zeros(n)


class Reference(ABC):
    n: int

    @abstractmethod
    def sample(self, t: float, out: RefSample) -> RefSample:
        """Write y_d(t) and its derivatives into ``out``."""

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, Y): per-joint bounds on |y_d| and |y_d'| over all t (Assumption 3)."""

    def sinusoid_params(self) -> tuple[np.ndarray, ...] | None:
        """(amplitude, omega, phase, offset) if this reference is a sinusoid (the compiled loop's form)."""
        return None

    def period(self) -> float | None:
        """The common period (s) of every moving joint, or None if there is none."""
        return None


class Sinusoid(Reference):
    """y_d,i(t) = offset_i + amplitude_i * sin(omega_i t + phase_i).

    The paper's y_d = 0.5 cos(0.2 t) is amplitude 0.5, omega 0.2 rad/s, phase pi/2.
    """

    def __init__(self, amplitude, omega, phase, offset):
        self.amplitude = np.asarray(amplitude, dtype=float)  # rad
        self.omega = np.asarray(omega, dtype=float)  # rad/s
        self.phase = np.asarray(phase, dtype=float)  # rad
        self.offset = np.asarray(offset, dtype=float)  # rad
        self.n = len(self.amplitude)

    def sample(self, t: float, out: RefSample) -> RefSample:
        kernels.sinusoid(t, self.amplitude, self.omega, self.phase, self.offset,
                         out.yd, out.yd_dot, out.yd_ddot)
        return out

    def bounds(self):
        return np.abs(self.offset) + np.abs(self.amplitude), np.abs(self.amplitude * self.omega)

    def sinusoid_params(self):
        return self.amplitude, self.omega, self.phase, self.offset

    def period(self):
        moving = (self.amplitude != 0) & (self.omega != 0)
        if not moving.any():
            return None
        w = np.abs(self.omega[moving])
        return float(2 * np.pi / w[0]) if np.allclose(w, w[0]) else None


class Setpoint(Sinusoid):
    """Constant y_d = value; y_d' = y_d'' = 0 (a sinusoid of zero amplitude)."""

    def __init__(self, value):
        value = np.asarray(value, dtype=float)  # rad
        zeros = np.zeros_like(value)
        super().__init__(zeros, zeros, zeros, value)
        self.value = value
