"""The reference interface, what a reference builder is given, and the registry of reference kinds.

A reference is evaluated in *blocks*: :meth:`Reference.fill` writes y_d, y_d' and y_d'' for the
control steps k0 .. k0 + B - 1 (t = k dt) into (B, n) arrays that the closed loop consumes row by
row (:mod:`blf_mujoco.loop`). So any reference kind, written in numpy or compiled, runs in the
compiled loop without the loop knowing its form, and the memory it needs is one block, whatever
the horizon. :meth:`Reference.sample` evaluates one instant (for a controller's reset, the
video's ghost arm, the feasibility check). y_d, y_d' and y_d'' are analytic and bounded
(Assumption 3 of the paper): :meth:`Reference.bounds` gives A and Y.

A kind is added by a parameter model (a :class:`~blf_mujoco.schema.StrictModel` with a ``kind``
literal; per-joint fields marked as in the scenario schema) and a builder
``build(params, ctx) -> Reference``, registered with :func:`register_reference`; ``ctx`` is a
:class:`ReferenceContext` (the joints, the control period, the scenario's initial q and its
model), so a kind never repeats what the scenario says. A scenario's ``[reference]`` table names
the kind by ``kind``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from blf_mujoco.references import checks
from blf_mujoco.references.sample import RefSample, block_times  # noqa: F401  (re-exported)
from blf_mujoco.registry import Registry
from blf_mujoco.schema import StrictModel

if TYPE_CHECKING:  # pragma: no cover
    import mujoco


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

    #: The key that :meth:`check`'s problems name (a kind's own, e.g. ``reference.q``).
    check_key = "reference"

    def extremes(self, t_end: float, q_center) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """``(A, tA, Y, tY)``: max abs(y_d - q_center) and max abs(y_d') per joint over [0, t_end]
        in closed form, with an instant (s) where each is reached (NaN where not stated); None
        where the kind has no closed form (then :meth:`check` samples)."""
        return None

    def check(self, t_end: float, q_center, b1, b2, dt: float | None = None) -> list[tuple[str, str]]:
        """Problems of y_d over [0, t_end]: ``(key, message)`` for each joint whose y_d leaves the
        position box abs(y_d - q_center) <= b1 or whose y_d' exceeds the velocity bound b2; [] if none.

        Exact (closed form, whatever the horizon or the length of a segment) for ``sinusoid``,
        ``setpoint``, ``waypoints`` (quintic: the extremes of y_d are waypoints or y_d(t_end), the
        peak of y_d' is 15/8 step / duration at mid-segment), ``table``, ruckig waypoints and
        ``cartesian`` (the extremes of each cubic of the spline,
        :func:`blf_mujoco.references.table.cubic_range`), looped or not. ``multisine`` has no closed
        form: proven by the amplitude bounds where they fit (abs(offset - q_center) + sum abs(a),
        sum abs(a w)), else sampled every ``dt`` and refined between samples with a bound on the
        next derivative, so no excursion hides between samples (:meth:`Multisine.check`). A kind
        registered from outside that defines neither :meth:`extremes` nor its own check is
        sampled every ``dt`` (default :data:`~blf_mujoco.references.checks.CHECK_DT`, 1 ms)."""
        ext = None
        if all(np.isfinite(np.asarray(x, float)).all() for x in (q_center, b1, b2)):
            with np.errstate(all="ignore"):
                ext = self.extremes(t_end, q_center)
        if ext is None or not (np.isfinite(ext[0]).all() and np.isfinite(ext[2]).all()):
            # no closed form, or non-finite values: the samples say where
            return checks.sampled_check(self, t_end, q_center, b1, b2, checks.CHECK_DT if dt is None else dt)
        return checks.box_problems(self.check_key, self.n, *ext, b1, b2)

    def peak_acceleration(self, t_end: float, dt: float | None = None) -> np.ndarray:
        """max abs(y_d'') per joint (rad/s^2) over [0, t_end], sampled every ``dt`` (for reporting)."""
        return checks.sampled_peak_acceleration(self, t_end, checks.CHECK_DT if dt is None else dt)


# ------------------------------------------------------------------------------------- the context
class ReferenceContext:
    """What a reference builder may use, as :class:`~blf_mujoco.controllers.ControllerContext` is
    for a controller's: the scenario's joints, control period, initial q and model. A kind that
    works in the model's space (``cartesian``: inverse kinematics) reads :attr:`model` and
    :attr:`q0` here, so the scenario names its model once, in ``[model]``.

    ``model``: the scenario's compiled model when the caller has it (:func:`blf_mujoco.build.build`
    passes the nominal model it compiled for the controller: the same kinematics as the plant);
    else ``compile_model``, called on the first read of :attr:`model` and kept (a kind that never
    reads it costs no compile). :func:`blf_mujoco.build.reference_context` makes one from a
    resolved scenario.
    """

    __slots__ = ("n", "dt", "q0", "_model", "_compile")

    def __init__(self, n: int, dt: float, q0=None, model: mujoco.MjModel | None = None,
                 compile_model: Callable[[], mujoco.MjModel] | None = None):
        self.n = int(n)  # joints
        self.dt = float(dt)  # control period (s)
        q = np.zeros(self.n) if q0 is None else np.array(np.broadcast_to(np.asarray(q0, float), (self.n,)))
        q.flags.writeable = False
        self.q0 = q  # (n,) rad, the scenario's initial.q (read-only)
        self._model, self._compile = model, compile_model

    @property
    def model(self) -> mujoco.MjModel:
        """The scenario's model (MjModel), compiled at most once."""
        if self._model is None:
            if self._compile is None:
                from blf_mujoco.errors import ConfigValueError

                raise ConfigValueError("reference.kind", "this reference kind needs the scenario's model, "
                                                         "which its caller did not give (ReferenceContext.model)")
            self._model = self._compile()
        return self._model

    def __repr__(self) -> str:
        return f"ReferenceContext(n={self.n}, dt={self.dt!r}, q0={self.q0.tolist()!r})"


# ------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ReferenceEntry:
    kind: str
    params: type[StrictModel]
    build: Callable[[StrictModel, ReferenceContext], Reference]
    description: str
    #: string parameters that name files: a relative one is resolved against the scenario file's
    #: folder when the scenario is loaded (an override given by --set, against the current folder)
    path_fields: tuple[str, ...] = ()


#: The reference kinds (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.references``).
REFERENCES: Registry[ReferenceEntry] = Registry(
    "references", "reference", group="blf_mujoco.references", built=("blf_mujoco.references", "Reference"))


def register_reference(kind: str, params: type[StrictModel], description: str, path_fields: tuple[str, ...] = ()):
    """Decorator: register ``build(params, ctx) -> Reference`` under ``kind`` (``params`` has its
    per-joint fields broadcast to length ``ctx.n`` before the builder sees them; ``ctx`` is a
    :class:`ReferenceContext`)."""

    def deco(build):
        REFERENCES.add(ReferenceEntry(kind, params, build, description, tuple(path_fields)))
        return build

    return deco


def reference_kinds() -> list[str]:
    return REFERENCES.kinds()


def get_reference(kind: str) -> ReferenceEntry:
    return REFERENCES.get(kind)


def build_reference(params: StrictModel, ctx: ReferenceContext) -> Reference:
    """The reference of a resolved scenario's ``[reference]`` table. A builder that returns no
    Reference, or raises anything but a ConfigValueError (SystemExit too: a plugin's code), is one
    ConfigValueError on reference.kind; a builder of the older form ``build(params, n)`` is told
    the form it must take."""
    from blf_mujoco.errors import ConfigValueError, describe_exception

    if not isinstance(ctx, ReferenceContext):
        raise TypeError(f"build_reference takes a ReferenceContext, got {type(ctx).__name__}")
    try:
        built = get_reference(params.kind).build(params, ctx)
    except ConfigValueError:
        raise
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a plugin's builder: one line, whatever it raised
        hint = (" (a reference builder is build(params, ctx), ctx a ReferenceContext: ctx.n joints, ctx.dt, "
                "ctx.q0, ctx.model)" if isinstance(exc, TypeError) and "ReferenceContext" in str(exc) else "")
        raise ConfigValueError("reference.kind", f"the builder of reference {REFERENCES.describe(params.kind)} "
                                                 f"raised {describe_exception(exc)}{hint}") from None
    return REFERENCES.check_built(params.kind, built, "reference.kind")
