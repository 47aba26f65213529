"""The controller interface and the controller registry.

A controller sees only what a real robot controller could: the time, the measured q and q', the
reference sample, and what its builder handed it (its own nominal model, the constraint set, the
control period, the run's random generator). It never sees the plant's MjData.

The one exception is declared: a controller registered with ``oracle=True`` also gets
``ControllerContext.oracle``, a model compiled separately from the plant's exact spec (its
M(q), bias and passive forces are the true ones). Such a controller is an upper bound for
comparison only, and says so in its description and its summary (``"oracle": True``).

A controller is added by writing one module that defines a parameter model and a builder and
registers them with :func:`register_controller`; the runner and the scenario loader find it by
the ``kind`` a scenario names.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from blf_mujoco.plant import NominalModel
from blf_mujoco.references import Reference, RefSample
from blf_mujoco.registry import Registry
from blf_mujoco.schema import StrictModel


@dataclass(frozen=True)
class ControllerContext:
    """What a controller builder may use."""

    n: int  # joints
    dt: float  # control period (s)
    nominal: NominalModel  # the controller's own model instance (M(q) only)
    reference: Reference  # for its bounds A, Y (Assumption 3)
    # The box, as read-only copies (a write raises): the constraints scored are the scenario's.
    q_center: np.ndarray  # (n,) centre of the position box (rad)
    b1: np.ndarray  # (n,) position half-widths (rad)
    b2: np.ndarray  # (n,) velocity bounds (rad/s)
    tau_d: np.ndarray  # (n,) torque bounds (N m)
    rng: np.random.Generator
    #: The plant's exact model (its own MjData), only for controllers registered with oracle=True.
    oracle: NominalModel | None = None
    #: ``sim.on_breakdown``: "stop" (a law undefined at a step ends the run) or "continue" (its
    #: ``fallback`` acts instead; a controller with a compiled form reads it)
    on_breakdown: str = "stop"


class Controller(ABC):
    """One small interface: :meth:`reset` once, then :meth:`compute` once per control period.

    ``signals`` maps names to length-n arrays that :meth:`compute` overwrites in place each call;
    the loop reads them through this mapping after every call (their values must be those used
    for the torque of that call). An attribute that holds one of these arrays cannot be rebound
    (``self.e1 = ...`` raises: write into it, ``self.e1[:] = ...``), so a controller cannot
    silently record stale arrays. ``barriers`` maps signal names to the widths that must hold
    strictly (|signal_i| < width_i), for the metrics. Both are checked when the controller is built
    (float arrays of shape (n,), names apart from the loop's own columns, widths > 0): a bad one is
    one line naming ``controller.kind``, before the run.

    What a controller must not change it gets read-only: q, q' and the reference sample
    (``ref.yd``, ``ref.yd_dot``, ``ref.yd_ddot``) in :meth:`reset` and :meth:`compute` are read-only
    views of the loop's own rows, and the box arrays of :class:`ControllerContext` read-only copies;
    a write into one raises (numpy's "assignment destination is read-only"). Only ``tau`` and the
    controller's own arrays are writable. Any exception from :meth:`compute` other than
    :class:`~blf_mujoco.errors.BarrierBreach` (SystemExit too; KeyboardInterrupt still interrupts)
    ends the run at that step with status "error", its stop reason naming the controller's kind
    and the exception; the run's outputs are kept (``blf-mujoco run`` exits 6).
    """

    n: int
    signals: dict[str, np.ndarray]
    barriers: dict[str, np.ndarray]

    def __setattr__(self, name: str, value) -> None:
        current = self.__dict__.get(name)
        if isinstance(current, np.ndarray) and current is not value:
            signals = self.__dict__.get("signals") or {}
            if any(current is s for s in signals.values()):
                raise AttributeError(
                    f"{type(self).__name__}.{name} is a recorded signal: write into it "
                    f"(self.{name}[:] = ...) instead of rebinding it, or the recorded values would be stale")
        object.__setattr__(self, name, value)

    def compiled_form(self):
        """The compiled law for :mod:`blf_mujoco.loop` (a tuple its compiled control phase takes),
        or None: the loop then calls :meth:`compute` back from compiled code."""
        return None

    @abstractmethod
    def reset(self, q: np.ndarray, qd: np.ndarray, ref: RefSample) -> None:
        """Initialise internal states at t = 0."""

    @abstractmethod
    def compute(self, t: float, q: np.ndarray, qd: np.ndarray, ref: RefSample, tau: np.ndarray) -> None:
        """Write the commanded torque (N m) into ``tau`` and advance internal states by one period.

        ``q``, ``qd`` and ``ref``'s arrays are read-only; ``tau`` (length n) is the only argument
        written. May raise :class:`blf_mujoco.errors.BarrierBreach` where the law is undefined (a
        *breakdown*): the run then stops (``sim.on_breakdown = "stop"``), or, to score every
        controller over the same horizon (``"continue"``), the loop calls the controller's
        ``fallback(t, q, qd, ref, tau)`` for that step if it defines one (same arguments as this;
        the BLF law's holds its barrier terms), else applies the nominal model's gravity torque.
        Any other exception ends the run with status "error".
        """

    def stop_reason(self, code: int, value: float | None = None) -> str:
        """Why a compiled form stopped with ``code`` (a controller without one never needs it)."""
        return f"the controller stopped (code {code})"

    def summary(self) -> dict:
        """Scalars describing the controller after a run (neurons, ...)."""
        return {}


@dataclass(frozen=True)
class ControllerEntry:
    kind: str
    params: type[StrictModel]
    build: Callable[[StrictModel, ControllerContext], Controller]
    description: str
    oracle: bool = False  # gets ControllerContext.oracle (the plant's exact model)


def _check_oracle(entry: ControllerEntry) -> None:
    if entry.oracle and "oracle" not in entry.description.lower():
        raise ValueError(f"controller {entry.kind!r} uses the plant's model: its description must say 'oracle'")


#: The controllers (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.controllers``).
CONTROLLERS: Registry[ControllerEntry] = Registry(
    "controllers", "controller", group="blf_mujoco.controllers",
    built=("blf_mujoco.controllers.base", "Controller"), check=_check_oracle)


def register_controller(kind: str, params: type[StrictModel], description: str, oracle: bool = False):
    """Decorator: register ``build(params, ctx) -> Controller`` under ``kind``.

    ``oracle=True``: the builder gets the plant's exact model as ``ctx.oracle``; the description
    must say that the controller is an oracle.
    """

    def deco(build):
        CONTROLLERS.add(ControllerEntry(kind, params, build, description, oracle))
        return build

    return deco


def controller_kinds() -> list[str]:
    return CONTROLLERS.kinds()


def get_controller(kind: str) -> ControllerEntry:
    return CONTROLLERS.get(kind)
