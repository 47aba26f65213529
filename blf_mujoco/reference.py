"""Reference trajectories y_d(t) with analytic first and second derivatives (Assumption 3), and
the registry of reference kinds.

A reference is evaluated in *blocks*: :meth:`Reference.fill` writes y_d, y_d' and y_d'' for the
control steps k0 .. k0 + B - 1 (t = k dt) into (B, n) arrays that the closed loop consumes row by
row (:mod:`blf_mujoco.loop`). So any reference kind, written in numpy or compiled, runs in the
compiled loop without the loop knowing its form, and the memory it needs is one block, whatever
the horizon. :meth:`Reference.sample` evaluates one instant (for a controller's reset, the
video's ghost arm, the feasibility check).

A kind is added by a parameter model (a :class:`~blf_mujoco.schema.StrictModel` with a ``kind``
literal; per-joint fields marked as in the scenario schema) and a builder, registered with
:func:`register_reference`; a scenario's ``[reference]`` table names it by ``kind``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from blf_mujoco import kernels
from blf_mujoco.schema import PerJoint, StrictModel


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
    def fill(self, k0: int, dt: float, yd: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray) -> None:
        """Write y_d, y_d', y_d'' at t = (k0 + i) dt, i = 0 .. B - 1, into the (B, n) arrays.

        t is computed as ``(k0 + i) * dt`` (one product per row), the same instants at which the
        loop steps."""

    def sample(self, t: float, out: RefSample) -> RefSample:
        """Write y_d(t) and its derivatives into ``out`` (one instant; not on the hot path)."""
        blocks = [np.zeros((1, self.n)) for _ in range(3)]
        self._fill_times(np.array([float(t)]), *blocks)
        out.yd[:], out.yd_dot[:], out.yd_ddot[:] = blocks[0][0], blocks[1][0], blocks[2][0]
        return out

    def _fill_times(self, t: np.ndarray, yd, yd_dot, yd_ddot) -> None:
        """Evaluate at arbitrary instants ``t`` (s); kinds override this or :meth:`sample`."""
        raise NotImplementedError(f"{type(self).__name__} evaluates only through fill()")

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, Y): per-joint bounds on |y_d| and |y_d'| over all t (Assumption 3)."""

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

    def fill(self, k0, dt, yd, yd_dot, yd_ddot) -> None:
        kernels.sinusoid_block(k0, dt, self.amplitude, self.omega, self.phase, self.offset, yd, yd_dot, yd_ddot)

    def sample(self, t: float, out: RefSample) -> RefSample:
        kernels.sinusoid(t, self.amplitude, self.omega, self.phase, self.offset, out.yd, out.yd_dot, out.yd_ddot)
        return out

    def bounds(self):
        return np.abs(self.offset) + np.abs(self.amplitude), np.abs(self.amplitude * self.omega)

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


# ------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ReferenceEntry:
    kind: str
    params: type[StrictModel]
    build: Callable[[StrictModel, int], Reference]
    description: str


_REGISTRY: dict[str, ReferenceEntry] = {}


def register_reference(kind: str, params: type[StrictModel], description: str):
    """Decorator: register ``build(params, n) -> Reference`` under ``kind`` (``params`` has its
    per-joint fields broadcast to length n before the builder sees them)."""

    def deco(build):
        if kind in _REGISTRY:
            raise ValueError(f"reference {kind!r} registered twice")
        _REGISTRY[kind] = ReferenceEntry(kind, params, build, description)
        return build

    return deco


def reference_kinds() -> list[str]:
    return sorted(_REGISTRY)


def get_reference(kind: str) -> ReferenceEntry:
    return _REGISTRY[kind]


def build_reference(params: StrictModel, n: int) -> Reference:
    """The reference of a resolved scenario's ``[reference]`` table."""
    return get_reference(params.kind).build(params, n)


class SinusoidRefCfg(StrictModel):
    kind: Literal["sinusoid"]
    amplitude: PerJoint  # rad
    omega: PerJoint  # rad/s
    phase: PerJoint = 0.0  # rad
    offset: PerJoint = 0.0  # rad


class SetpointRefCfg(StrictModel):
    kind: Literal["setpoint"]
    value: PerJoint  # rad


@register_reference("sinusoid", SinusoidRefCfg, "offset + amplitude sin(omega t + phase), per joint")
def _build_sinusoid(p: SinusoidRefCfg, n: int) -> Reference:
    return Sinusoid(p.amplitude, p.omega, p.phase, p.offset)


@register_reference("setpoint", SetpointRefCfg, "constant y_d = value")
def _build_setpoint(p: SetpointRefCfg, n: int) -> Reference:
    return Setpoint(p.value)
