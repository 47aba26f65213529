"""The closed loop's driver and its control phases: :class:`Loop` runs the one compiled control
step (:func:`blf_mujoco.phases.run`, the phases of a control period in their order) over a run's
horizon, for every caller (the runner, the dm_control task, the Gymnasium env).

The control phase is either the compiled BLF law (:class:`CompiledBLF`: the controller's compiled
form, the records of :mod:`blf_mujoco.views`) or a call back into Python (:class:`PythonControl`,
any other controller; an environment's action phase).

Between calls of :func:`~blf_mujoco.phases.run` the driver refills the input block (reference,
disturbances, noise: ``BLOCK`` steps of each, so memory does not grow with the horizon), applies
scheduled model events (a payload picked up or dropped, at the start of its period), hands full
record blocks to the recorder, closes the reference periods of the parameter change
(:func:`blf_mujoco.metrics.period_window`, the metrics' own rule) and returns to its caller for
progress and observers.
"""

from __future__ import annotations

import math

import numpy as np

from blf_mujoco import kernels, learning, stage_timers
from blf_mujoco.metrics import needs_minv_e3_true, needs_qdd, period_window
from blf_mujoco.phases import BREAKDOWN, CALLBACK_ERROR, DIVERGED, NOT_CALLED, REJECTED, Callback, observe, run
from blf_mujoco.views import (
    LOOP_SIGNALS,
    PLACEHOLDER,
    QDM,
    QM,
    TAU_CMD,
    YD,
    YD_DDOT,
    YD_DOT,
    BLFLaw,
    Inputs,
    NNView,
    NominalView,
    PlantView,
    readonly,
    signal_table,
)

__all__ = ["BLOCK", "LOOP_SIGNALS", "DIVERGED", "REJECTED", "CALLBACK_ERROR", "BREAKDOWN", "Callback", "run",
           "readonly", "signal_table", "PythonControl", "CompiledBLF", "control_phase", "GravityFallback",
           "fallback_for", "Loop"]

#: Steps per input block and per record block.
BLOCK = 4096



# ----------------------------------------------------------------------------- control phases
class PythonControl:
    """The control phase as a call back into a Python :class:`~blf_mujoco.controllers.Controller`.

    Each call computes tau_cmd from the loop's measured state and reference (read-only views of
    the signal table's rows, no copies: a write into q, q' or the reference raises, so a controller
    cannot change what is recorded and scored; only ``tau`` is writable), then reads the
    controller's ``signals`` through the interface into the record table (so a controller cannot
    lose them by rebinding an array: what it exposes at each step is what is recorded) and the
    approximator's counters (active / allocated neurons).

    An exception from the controller (SystemExit too) is its failure: kept as ``failure``, it ends
    the run at that step (code :data:`CALLBACK_ERROR`, status "error", the step not recorded).
    KeyboardInterrupt still interrupts the run: kept as ``error``, the driver re-raises it.
    """

    mode = 0

    def __init__(self, controller, L: np.ndarray, dt: float, fallback=None):
        from blf_mujoco.references import RefSample

        self.controller = controller
        #: None: a BarrierBreach from compute stops the run; else ``fallback(t, q, qd, ref, tau)``
        #: computes the torque of that step and the run goes on (sim.on_breakdown = "continue")
        self.fallback = fallback
        self.breakdown: BaseException | None = None  # the first breakdown the fallback covered
        self.L = L
        self.dt = dt
        self.names = tuple(controller.signals)
        self.C = np.zeros((max(len(self.names), 1), L.shape[1]))[: len(self.names)]
        if not self.names:
            self.C = np.zeros((0, L.shape[1]))
        self.counts = np.zeros(2, dtype=np.int64)
        self.ref = RefSample(0)
        self.ref.yd, self.ref.yd_dot, self.ref.yd_ddot = readonly(L[YD]), readonly(L[YD_DOT]), readonly(L[YD_DDOT])
        self.qm, self.qdm, self.tau = readonly(L[QM]), readonly(L[QDM]), L[TAU_CMD]
        self.approx = getattr(controller, "approximator", None)
        self.stop: BaseException | None = None  # why the controller stopped (a BarrierBreach)
        self.failure: BaseException | None = None  # an exception it raised: the run ends "error"
        self.error: BaseException | None = None  # KeyboardInterrupt: re-raised by the driver
        self.nn_time_ns = lambda: getattr(controller, "nn_time_ns", 0)
        self.callback = Callback(self._control)

    def _read_signals(self) -> None:
        signals = self.controller.signals
        if tuple(signals) != self.names:
            raise RuntimeError(f"{type(self.controller).__name__}.signals changed its keys during the run "
                               f"(from {list(self.names)} to {list(signals)})")
        for row, name in zip(self.C, self.names):
            row[:] = signals[name]

    def _control(self, k: int) -> int:
        from blf_mujoco.errors import BarrierBreach

        try:
            try:
                self.controller.compute(k * self.dt, self.qm, self.qdm, self.ref, self.tau)
                code = 0
            except BarrierBreach as b:
                if self.fallback is None:
                    self.stop, code = b, 1
                else:
                    if self.breakdown is None:
                        self.breakdown = b
                    self.fallback(k * self.dt, self.qm, self.qdm, self.ref, self.tau)
                    code = BREAKDOWN
            self._read_signals()
            a = self.approx
            self.counts[0] = a.n_active if (a is not None and code in (0, BREAKDOWN)) else 0
            self.counts[1] = a.n_neurons if a is not None else 0
            return code
        except KeyboardInterrupt as exc:  # a C caller cannot take it: kept, re-raised by the driver
            self.error = exc
            return CALLBACK_ERROR
        except BaseException as exc:  # noqa: BLE001 - the controller failed (SystemExit too): the run ends
            self.failure = exc
            return CALLBACK_ERROR

    def stop_reason(self, code: int) -> str:
        if code == CALLBACK_ERROR:
            from blf_mujoco.errors import describe_exception

            return f"raised {describe_exception(self.failure)}"
        return str(self.stop)

    def breakdown_reason(self, code: int, value: float) -> str:
        return str(self.breakdown)

    def args(self):
        law, nom, nn = PLACEHOLDER
        return self.mode, law, nom, nn, self.callback


class CompiledBLF:
    """The control phase as the compiled BLF law; the controller object only holds the arrays."""

    mode = 1

    def __init__(self, controller, L: np.ndarray, law: BLFLaw, nom: NominalView, nn: NNView, table: np.ndarray):
        self.controller = controller
        self.L = L
        self.law, self.nom, self.nn = law, nom, nn
        self.names = tuple(controller.signals)
        self.C = table  # the controller's signals are the rows of this table
        self.counts = np.zeros(2, dtype=np.int64)
        self.error = None

    def stop_reason(self, code: int) -> str:
        return self.controller.stop_reason(code)

    def breakdown_reason(self, code: int, value: float) -> str:
        return self.controller.stop_reason(code, value)

    def args(self):
        return self.mode, self.law, self.nom, self.nn, NOT_CALLED


def control_phase(controller, L: np.ndarray, dt: float, engine: str, fallback=None):
    """The control phase for ``controller``: compiled if it has a compiled form and ``engine`` is
    not "python". ``fallback``: what acts where the law is undefined (None: the run stops there;
    :func:`fallback_for`)."""
    form = controller.compiled_form() if engine != "python" and hasattr(controller, "compiled_form") else None
    if form is None:
        return PythonControl(controller, L, dt, fallback)
    return CompiledBLF(controller, L, *form)


class GravityFallback:
    """The generic fallback of a controller that declares none: the nominal model's gravity
    torque G(q) at the measured q (holds the arm where it is, up to the model's error)."""

    def __init__(self, nominal):
        self.nominal = nominal

    def __call__(self, t, q, qd, ref, tau) -> None:
        self.nominal.gravity(q, tau)


def fallback_for(controller, nominal, on_breakdown: str):
    """The fallback of a run with ``sim.on_breakdown`` (docs/outputs.md): None for "stop"; for
    "continue" the controller's own ``fallback`` method (the BLF law's held barriers), else
    :class:`GravityFallback`."""
    if on_breakdown != "continue":
        return None
    own = getattr(controller, "fallback", None)
    return own if callable(own) else GravityFallback(nominal)


# ----------------------------------------------------------------------------- the driver
class Loop:
    """Drives :func:`run` over a run's horizon, for every caller (runner, dm_control, Gymnasium).

    ``control`` is the control phase (:func:`control_phase`, or an environment's action phase),
    built over the signal table ``control.L`` (:func:`signal_table`). ``make_recorder(names)``
    builds the :class:`blf_mujoco.recording.Recorder` that takes each finished block of rows, from
    the names of the controller's signals; it is called at the first step, so that a phase may
    still attach a controller's signals before it (the environments do).
    :meth:`step_to` advances to a step; :meth:`observe` gives the observation of the next step.
    """

    def __init__(self, setup, control, make_recorder):
        res = setup.resolved
        self.setup = setup
        self.n = n = res.n
        self.dt = res.control_dt
        self.steps = res.steps
        self.control = control
        self._make_recorder = make_recorder
        self.recorder = None
        self.L = control.L
        plant = setup.plant
        d = plant.data
        self.P = PlantView(m=plant.model._address, d=d._address, qpos=d.qpos, qvel=d.qvel, qacc=d.qacc,
                           ctrl=d.ctrl, actuator_force=d.actuator_force,
                           qfrc_bias=d.qfrc_bias, qfrc_passive=d.qfrc_passive, qfrc_applied=d.qfrc_applied,
                           lo=plant.tau_lo, hi=plant.tau_hi, rhs=np.zeros((2, n)), sol=np.zeros((2, n)),
                           substeps=res.cfg.sim.control_decimation, score_qdd=False, e3_row=-1)
        self._keep = (plant.model, d)  # the addresses stay valid while these live
        z = lambda: np.zeros((BLOCK, n))  # noqa: E731
        setup.delay_ring.fill(0.0)
        self.I = Inputs(yd=z(), yd_dot=z(), yd_ddot=z(), dist=z(), noise_q=z(), noise_qd=z(),
                        quant_q=setup.quantum_q, quant_qd=setup.quantum_qd, ring=setup.delay_ring)
        self.stream = setup.injection_stream()
        self.buf = None  # (BLOCK, recorder width), with the recorder
        self.clock = np.zeros(2, dtype=np.int64)
        self.nn_ns = np.zeros(3, dtype=np.int64)  # NN time: sampled ns, sampled steps, steps (phases.run)
        self.bd = np.array([-1.0, 0.0, 0.0, 0.0])  # breakdown: first step, steps, first code, value
        self.k = 0  # the next control period to run
        self.b0 = 0  # the first period of the current block
        self.code = 0
        self._events = sorted(setup.payload.steps())
        self._next_event = 0
        self.track(getattr(control, "controller", None))
        self._fill()

    # -------------------------------------------------------------- parameter change per period
    def track(self, controller) -> None:
        """Report the parameter change of ``controller``'s approximator per reference period (the
        environments call it when a controller is attached, before its first update)."""
        self._periods_init(getattr(controller, "approximator", None), self.setup.reference.period())

    def _periods_init(self, approximator, period: float | None) -> None:
        """Per period of a periodic reference, the relative change of the approximator's parameters
        ||theta(end) - theta(start)|| / ||theta(end)|| (``param_change``; None without both).
        Periods are the metrics' windows (:func:`blf_mujoco.metrics.period_window`); the
        parameters are read after the update of a window's last step (a policy that computes
        outside the loop, as the environments' do, has not yet updated for the next step)."""
        params = approximator.parameters() if approximator is not None else None
        self.param_change: list[float] | None = None
        self._params = None
        #: [metrics.learning] (blf_mujoco/learning.py), scored at the same windows; None: off
        self.learning = learning.scorer_for(self.setup, approximator)
        self._windows = False  # whether the loop stops at the windows' ends
        self._fed = 0  # the first step not yet given to the learning scorer's excitation sums
        if (params is None and self.learning is None) or not period:
            return
        if params is not None:
            self._params, self._prev = params, params.copy()
            self.param_change = []
        self._windows = True
        self._period = float(period)
        self._window, self._window_start = 0, 0
        self._next_boundary = self._boundary(0)

    def _window_of(self, k: int) -> int:
        return period_window(k * self.dt, self._period)  # the metrics' rule, the one definition

    def _boundary(self, w: int) -> int:
        """The first step of window w + 1."""
        kb = max(int(math.ceil((w + 1) * self._period / self.dt)), 1)
        while kb > 1 and self._window_of(kb - 1) > w:
            kb -= 1
        while self._window_of(kb) <= w:
            kb += 1
        return kb

    def _feed(self, k: int) -> None:
        """Rows of the steps before k in the current block to the learning scorer's excitation sums."""
        if self.learning is not None and k > self._fed:
            self.learning.rows(self.buf[self._fed - self.b0: k - self.b0])
            self._fed = k

    def _close_window(self) -> None:
        p = self._params
        if p is not None:
            if p.flags.c_contiguous and p.dtype == np.float64:
                change, norm = kernels.param_change(p, self._prev)  # and _prev = the parameters now
            else:  # parameters held as a strided view or another dtype: numpy's norm
                change, norm = float(np.linalg.norm(p - self._prev)), float(np.linalg.norm(p))
                self._prev[:] = p
            self.param_change.append(change / norm if norm > 0 else (0.0 if change == 0 else math.inf))
        if self.learning is not None:
            self._feed(self.k)
            self.learning.close(self.k - self._window_start)
        self._window += 1
        self._window_start = self.k
        self._next_boundary = self._boundary(self._window)

    # -------------------------------------------------------------- blocks
    def _fill(self) -> None:
        rows = min(BLOCK, self.steps - self.b0)
        I = self.I
        self.setup.reference.fill(self.b0, self.dt, I.yd[:rows], I.yd_dot[:rows], I.yd_ddot[:rows])
        self.stream.fill(self.b0, rows, I.dist, I.noise_q, I.noise_qd)

    def _start_recording(self) -> None:
        self.recorder = self._make_recorder(self.control.names)
        self.buf = np.zeros((BLOCK, self.recorder.width))
        # Scoring work only for what is recorded: q'' and M^-1 e3 with the true M where a metric
        # needs them (the recorder drops the columns by the same rule).
        names = self.recorder.layout.names
        e3_row = self.control.names.index("e3") if needs_minv_e3_true(names) else -1  # a row of control.C
        self.P = self.P._replace(score_qdd=needs_qdd(names), e3_row=e3_row)
        if self.learning is not None:
            self.learning.bind(self.recorder.layout)

    def _next_block(self) -> None:
        self._feed(self.b0 + BLOCK)
        owned = self.recorder.takes_rows  # every row kept: hand the block over, write into a new one
        self.recorder.consume(self.buf[: BLOCK], self.b0, last=False, owned=owned)
        if owned:
            self.buf = np.empty_like(self.buf)
        self.b0 += BLOCK
        self._fill()

    def _apply_events(self) -> None:
        while self._next_event < len(self._events) and self._events[self._next_event] <= self.k:
            self.setup.apply_events(self._events[self._next_event])
            self._next_event += 1

    # -------------------------------------------------------------- stepping
    def compile(self) -> None:
        """Compile :func:`run` for these argument types (first use in a process; then cached)."""
        mode, law, nom, nn, callback = self.control.args()
        run(0, 0, 0, self.dt, self.P, self.I, self.L, self.control.C, np.zeros((1, 1)), self.control.counts,
            mode, law, nom, nn, callback, self.clock, self.nn_ns, np.array([-1.0, 0.0, 0.0, 0.0]))

    @property
    def done(self) -> bool:
        return self.code != 0 or self.k >= self.steps

    def observe(self) -> None:
        """The observation of period k (reference and measured state) into the signal table.

        After the last period (k = steps) there is no input row: the reference at t = k dt and the
        state measured without noise."""
        if self.k >= self.steps:
            if self.code == 0:
                from blf_mujoco.references import RefSample

                ref = RefSample(0)
                ref.yd, ref.yd_dot, ref.yd_ddot = self.L[YD], self.L[YD_DOT], self.L[YD_DDOT]
                self.setup.reference.sample(self.k * self.dt, ref)
                zero = np.zeros(self.n)
                kernels.measure(self.P.qpos, self.P.qvel, zero, zero, self.I.quant_q, self.I.quant_qd,
                                self.L[QM], self.L[QDM])
            return
        if self.k == self.b0 + BLOCK:
            self._next_block()
        observe(self.k - self.b0, self.I, self.L, self.P.qpos, self.P.qvel)

    def step_to(self, k_end: int) -> int:
        """Run periods until ``k_end`` (or a stop); returns the code (0: still running or done)."""
        k_end = min(k_end, self.steps)
        if self.recorder is None:
            self._start_recording()
        mode, law, nom, nn, callback = self.control.args()
        with stage_timers.paused():  # MuJoCo's stage clock: 28-32 calls a step, unread (stage_timers.py)
            return self._run_to(k_end, mode, law, nom, nn, callback)

    def _run_to(self, k_end: int, mode, law, nom, nn, callback) -> int:
        c = self.control
        while self.k < k_end and self.code == 0:
            if self.k == self.b0 + BLOCK:
                self._next_block()
            self._apply_events()
            stop = min(k_end, self.b0 + BLOCK)
            if self._windows:
                stop = min(stop, self._next_boundary)
            if self._next_event < len(self._events):
                stop = min(stop, max(self._events[self._next_event], self.k + 1))
            k, code = run(self.k, stop, self.b0, self.dt, self.P, self.I, self.L, c.C, self.buf, c.counts,
                          mode, law, nom, nn, callback, self.clock, self.nn_ns, self.bd)
            self.k = k
            if self._windows and k >= self._next_boundary:
                self._close_window()
            if code == CALLBACK_ERROR and c.error is not None:  # Ctrl-C, or an agent's phase raised
                err, c.error = c.error, None
                raise err
            self.code = code  # CALLBACK_ERROR with the phase's failure: the controller failed
        return self.code

    def finish(self) -> None:
        """Hand the last, partial block to the recorder (call once, when the run ends)."""
        if self.recorder is None:
            self._start_recording()
        if self._windows and self.k > self._window_start:  # the last (maybe partial) period
            self._close_window()
        self.recorder.consume(self.buf[: self.k - self.b0], self.b0, last=True)

    def snapshot(self) -> "Loop":
        """A finished copy of this loop (its recorder copied), to score a run that goes on."""
        import copy

        snap = copy.copy(self)
        snap.recorder = copy.deepcopy(self.recorder)
        if self._params is not None:
            snap._prev, snap.param_change = self._prev.copy(), list(self.param_change)
        if self.learning is not None:
            snap.learning = self.learning.copy()
        snap.finish()
        return snap

    def breakdown(self) -> dict:
        """The first breakdown: ``{"time" (s) or None, "steps", "reason"}``. A run that stopped at
        it (``sim.on_breakdown = "stop"``) has one step; one that went on counts every step under
        the fallback."""
        if self.code > 0:  # the controller stopped the run: the law was undefined there
            return {"time": (self.k - 1) * self.dt, "steps": 1, "reason": self.control.stop_reason(self.code)}
        if self.bd[0] < 0:
            return {"time": None, "steps": 0, "reason": None}
        t = float(self.bd[0]) * self.dt
        why = self.control.breakdown_reason(int(self.bd[2]), float(self.bd[3]))
        return {"time": t, "steps": int(self.bd[1]), "reason": f"t = {t:.4f} s: {why}"}

    def stop_reason(self) -> str | None:
        """Why the run stopped, or None."""
        t = f"t = {(self.k - 1) * self.dt:.4f} s"
        if self.code == 0:
            return None
        if self.code == CALLBACK_ERROR:  # the step it failed at (k) is not recorded
            return f"t = {self.k * self.dt:.4f} s: {self._controller_name()} {self.control.stop_reason(self.code)}"
        if self.code == DIVERGED:
            return f"{t}: simulation diverged ({self.setup.plant.diverged() or 'state beyond 1e10'})"
        if self.code == REJECTED:
            return (f"{t}: control rejected: MuJoCo discarded the commanded torque (mjWARN_BADCTRL: "
                    f"non-finite or beyond 1e10 N m) and applied none")
        return f"{t}: {self.control.stop_reason(self.code)}"

    def _controller_name(self) -> str:
        """``controller 'kind' (origin)``, with its approximator's kind if it has one."""
        from blf_mujoco import plugins

        params = self.setup.resolved.controller
        name = f"controller {plugins.describe_kind('controllers', params.kind)}"
        approx = getattr(params, "approximator", None)
        if isinstance(approx, dict) and approx.get("kind") not in (None, "none"):
            name += f" with approximator {plugins.describe_kind('approximators', approx['kind'])}"
        return name

    @property
    def nn_time_s(self) -> float:
        """Seconds spent in the NN so far (compiled: timed inside the loop on every
        :data:`~blf_mujoco.phases.NN_TIMED_EVERY`-th NN step, scaled to all; Python: by the controller)."""
        if self.control.mode == 1:
            ns, sampled, steps = (int(x) for x in self.nn_ns)
            return ns / sampled * steps * 1e-9 if sampled else 0.0
        get = getattr(self.control, "nn_time_ns", None)
        return float(get()) * 1e-9 if get is not None else 0.0
