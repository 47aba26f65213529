"""Running a scenario: build it, drive the one closed loop over its horizon, score and write it.

- :mod:`blf_mujoco.build`: the resolved scenario -> live objects (:class:`~blf_mujoco.build.Setup`).
- :mod:`blf_mujoco.loop`: the control step, written once, and its driver.
- :mod:`blf_mujoco.recording`: blocks of rows -> metrics (online), series (memory or disk), preview.
- :mod:`blf_mujoco.outputs`: the run folder, written whole or not at all.

A run ends with a status named after what happened (:data:`blf_mujoco.metrics.STATUSES`): "ok",
"violated" (the realised state left the box), "breakdown" (the controller's law was undefined, a
barrier reached: the run stopped there with ``sim.on_breakdown = "stop"``, the last row holding the
state at the breach with NaN torque since none was applied, or went on under the controller's
fallback with "continue"), "diverged", "rejected" (MuJoCo discarded the commanded torque:
non-finite or beyond 1e10 N m), or "error" (a Python controller raised in ``compute``: a plugin's
failure; the run ends at that step, which is not recorded, and the stop reason names the controller
and the exception). All keep their logs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blf_mujoco import learning, loop, metrics
from blf_mujoco.build import Setup, build
from blf_mujoco.outputs import RunFolder, atomic_path, write_atomic, write_json
from blf_mujoco.recording import DiskSink, Layout, Observer, Recorder
from blf_mujoco.scenario import Resolved, Scenario, resolve

__all__ = ["EXIT_CODES", "Observer", "RunResult", "Setup", "build", "engine_for", "estimate_wall_s", "execute",
           "finish", "run_scenario", "simulate", "write_outputs"]

#: Exit codes of ``blf-mujoco run`` by status (2: invalid input): 3 a constraint violated (the
#: state left the box) or a breakdown (the controller's law undefined: a barrier reached).
EXIT_CODES = {"ok": 0, "violated": 3, "breakdown": 3, "diverged": 4, "rejected": 5, "error": 6}

#: Statuses set by how the loop stopped, whatever the metrics say (the others: metrics.Accumulator).
_STATUS_BY_CODE = {loop.REJECTED: "rejected", loop.CALLBACK_ERROR: "error"}

_PROGRESS_EVERY = loop.BLOCK  # control periods between progress reports

# ------------------------------------------------------------------------ planned wall time
#: Microseconds per control period of the closed loop, a + b n for n joints (one physics step
#: included), by engine. Measured with ``python bench/closed_loop.py`` (wall clock, median; docs/speed.md)
#: and the compare presets (runner.simulate of each preset on paper_one_link_corrected and
#: panda_sine, 4000 periods) on a 2-core x86-64 machine: compiled BLF with the online LWNN 2.55 us
#: (1 joint) and 7.57 us (Panda, 7 joints); in the Python engine pd, pd_gravity, ctc_oracle 17-31
#: us, BLF with the RBF network 61-82 us, cbf_qp (a QP each period) 168-172 us. Times 1.5 for a
#: slower or busier machine, and the Python engine's from the slowest (cbf_qp): an upper estimate
#: (the other Python controllers run 2-15 x faster).
STEP_COST_US = {"compiled": (2.6, 1.25), "python": (251.0, 1.0)}
#: Microseconds of each further physics step of a control period (sim.control_decimation > 1):
#: mj_step alone with the stage timers paused as the loop runs it, 1.21 us (1 joint) and 3.22 us
#: (7 joints) in bench/closed_loop.py, times 1.5.
PHYSICS_STEP_US = (1.3, 0.5)
#: Microseconds per video frame: 25 ms added per frame (docs/video.md), times 1.5.
VIDEO_FRAME_US = 38_000.0
#: ``blf-mujoco run`` and ``compare`` print the plan (steps, estimated wall time) on stderr when the
#: estimate exceeds this (s), and refuse a plan estimated beyond :data:`MAX_ESTIMATED_WALL_S`
#: unless ``--yes`` is given.
ANNOUNCE_WALL_S = 60.0
#: An hour: 1.4e7 control periods in the Python engine, 3.2e8 on Panda compiled (at 1 kHz, 4 and
#: 88 hours simulated), well past any run of the shipped scenarios (31 s of simulated time at most),
#: but short of the days a mistyped t_end or timestep asks for.
MAX_ESTIMATED_WALL_S = 3600.0


#: The same measurements without the margin and with the Python engine's typical controller (pd,
#: ctc: 17-31 us), for the time a batch of runs is expected to take (not for refusing one).
TYPICAL_STEP_COST_US = {"compiled": (1.7, 0.84), "python": (25.0, 1.0)}
#: Seconds to build a run (compile the models, build the reference and the controller), typical.
BUILD_S = 0.3


def estimate_wall_s(res: Resolved, engine: str, typical: bool = False) -> float:
    """An upper estimate of the wall time (s) of the closed loop of ``res`` in ``engine``
    (:data:`STEP_COST_US`), its video frames included; ``typical``: the expected time instead
    (:data:`TYPICAL_STEP_COST_US`, the build included), for a batch's estimate."""
    n, K = res.n, res.steps
    a, b = (TYPICAL_STEP_COST_US if typical else STEP_COST_US)[engine]
    pa, pb = PHYSICS_STEP_US
    us = K * (a + b * n) + K * (res.cfg.sim.control_decimation - 1) * (pa + pb * n)
    if res.cfg.video.enabled:
        us += res.cfg.sim.t_end * res.cfg.video.fps * VIDEO_FRAME_US
    return us * 1e-6 + (BUILD_S if typical else 0.0)


def likely_engine(res: Resolved) -> str:
    """The engine a resolved scenario will run in, without building it (:func:`engine_for` is
    exact): the BLF law with no approximator or the LWNN is compiled unless sim.engine says "python"."""
    ctrl = res.controller.model_dump()
    approx = (ctrl.get("approximator") or {}).get("kind", "none")
    compiled = ctrl.get("kind") == "blf" and approx in ("none", "lwnn") and res.cfg.sim.engine != "python"
    return "compiled" if compiled else "python"


def expected_seconds(res: Resolved) -> float:
    """The expected wall time of one run (s), for a batch's estimate."""
    return estimate_wall_s(res, likely_engine(res), typical=True)


def duration(seconds: float) -> str:
    """``seconds`` as "45 s", "12 min", "3.5 h" or "150 days"."""
    value, unit = seconds, "s"
    for name, size in (("days", 2 * 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            value, unit = seconds / (86400.0 if name == "days" else size), name
            break
    return f"{value:.3g} {unit}" if value < 1000 else f"{value:.0f} {unit}"


@dataclass
class RunResult:
    status: str  # metrics.STATUSES: "ok", "violated", "breakdown", "diverged", "rejected", "error"
    stop_reason: str | None
    series: Mapping[str, np.ndarray]  # the recorded rows (every output.record_every-th, and the last)
    metrics: dict
    warnings: dict[str, int] = field(default_factory=dict)
    preview: dict[str, np.ndarray] = field(default_factory=dict)  # a bounded subset of series (plots)


def engine_for(setup: Setup) -> str:
    """"compiled" or "python", from ``sim.engine`` and whether the controller has a compiled form."""
    wanted = setup.resolved.cfg.sim.engine
    form = getattr(setup.controller, "compiled_form", None)
    reason = None if form is not None and form() is not None else (
        f"controller {type(setup.controller).__name__} with this approximator has no compiled form "
        f"(compiled: blf with approximator none or lwnn)")
    if wanted == "compiled" and reason:
        raise setup.resolved.scenario.error("sim.engine", f"'compiled' is not available: {reason}")
    return "python" if wanted == "python" or reason else "compiled"


def recorder_factory(setup: Setup, sink, drop_disturbance: bool):
    """``make_recorder(names)`` for :class:`loop.Loop`: the layout, the metrics accumulator and
    the sink of one run (one definition for the runner and the environments)."""
    res = setup.resolved

    def make(names: tuple[str, ...]) -> Recorder:
        layout = Layout(res.n, names)
        acc = metrics.Accumulator(res.n, setup.constraints, res.cfg.metrics.settle_time,
                                  setup.reference.period(), layout)
        drop = ((("disturbance",) if drop_disturbance else ()) + (() if metrics.needs_qdd(layout.names) else ("qdd",))
                + (() if metrics.needs_minv_e3_true(layout.names) else ("minv_e3_true",)))
        return Recorder(layout, acc, sink, res.cfg.output.record_every, drop)

    return make


def simulate(setup: Setup, progress: Callable[[int], None] | None = None,
             observers: tuple[Observer, ...] = (), sink=None) -> RunResult:
    """Run the closed loop from t = 0 to sim.t_end (or an early stop).

    ``sink``: where the recorded rows go (:class:`~blf_mujoco.recording.MemorySink` by default;
    a :class:`~blf_mujoco.recording.DiskSink` streams them to a folder).
    """
    res = setup.resolved
    K, dt = res.steps, res.control_dt
    engine = engine_for(setup)
    fallback = loop.fallback_for(setup.controller, setup.nominal, res.cfg.sim.on_breakdown)
    control = loop.control_phase(setup.controller, loop.signal_table(res.n), dt, engine, fallback)
    stream_any = setup.injection_stream().any_disturbance
    lp = loop.Loop(setup, control, recorder_factory(setup, sink, not stream_any))
    lp.compile()  # first use in a process: outside the timed loop
    wall0 = time.perf_counter()
    failed = True
    try:
        while not lp.done:
            k = lp.k
            nxt = min([K, (k // _PROGRESS_EVERY + 1) * _PROGRESS_EVERY]
                      + [-(-k // o.every) * o.every + 1 for o in observers])
            lp.step_to(nxt)
            if lp.code:
                break
            for obs in observers:
                if (lp.k - 1) % obs.every == 0:
                    obs(lp.k - 1, lp.k * dt, setup)
            if progress is not None:
                progress(lp.k)
        failed = False
    finally:  # close() when the run ended (whatever its status); abort() when it raised
        for obs in observers:
            (getattr(obs, "abort", obs.close) if failed else obs.close)()
    lp.finish()
    wall = time.perf_counter() - wall0
    result = finish(setup, lp, wall, setup.controller)
    result.metrics["engine"] = engine
    return result


def finish(setup: Setup, lp: loop.Loop, wall: float, controller) -> RunResult:
    """Series and metrics of a finished run: the one path from a loop's records to metrics, for
    the runner and the environments (:mod:`blf_mujoco.envs`). ``controller`` (None for an agent
    that is not one of ours) gives the summary."""
    res, plant = setup.resolved, setup.plant
    rec = lp.recorder
    stop_reason = lp.stop_reason()
    diverged = lp.code == loop.DIVERGED
    if lp.code == 0 and plant.diverged():  # a warning MuJoCo raised that the state checks did not see
        diverged = True
        stop_reason = f"t = {lp.k * res.control_dt:.4f} s: simulation diverged ({plant.diverged()})"
    summary = controller.summary() if controller is not None else {}
    m = rec.accumulator.result(res.control_dt, res.steps, stop_reason, diverged, wall, summary,
                               plant.warnings(),
                               status_override=_STATUS_BY_CODE.get(lp.code),
                               breakdown=lp.breakdown())
    m["q0"] = [float(v) for v in setup.q0]  # rad, the initial state this run started from
    m["qd0"] = [float(v) for v in setup.qd0]  # rad/s
    m["on_breakdown"] = res.cfg.sim.on_breakdown
    m["rows_recorded"] = rec.rows_kept
    m["record_every"] = rec.every
    m["reference_peak_acceleration"] = [float(v) for v in setup.reference.peak_acceleration(res.cfg.sim.t_end)]
    if lp.param_change is not None and "rms_e1_by_period" in m:
        m["param_change_by_period"] = list(lp.param_change)
    approx = getattr(controller, "approximator", None)
    if lp.learning is not None:  # [metrics.learning] (blf_mujoco/learning.py)
        m.update(lp.learning.result())
    elif res.cfg.metrics.learning is not None:
        m.update(learning.no_approximator())
    if approx is not None and approx.n_neurons > 0 and wall > 0:
        m["nn_time_share"] = lp.nn_time_s / wall  # share of the closed loop's wall time in the NN
    series = rec.sink.finish({"joint_names": np.array(res.joint_names)})
    return RunResult(m["status"], stop_reason, series, m, plant.warnings(), rec.preview())


def execute(setup: Setup, out_dir: Path | None, progress=None, make_observers=None) -> RunResult:
    """Simulate and, with ``out_dir``, write the run folder whole (staged, then renamed into place;
    :mod:`blf_mujoco.outputs`). The folder is checked before the simulation starts.

    ``make_observers(folder)`` builds the observers with the folder where relative outputs go
    (the staging folder, committed with the rest).
    """
    res = setup.resolved
    if out_dir is None:
        observers = make_observers(None) if make_observers else ()
        return simulate(setup, progress, observers)
    folder = RunFolder(out_dir, res.scenario.source)
    with folder.writing() as staging:
        observers = make_observers(staging) if make_observers else ()
        result = simulate(setup, progress, observers, sink=DiskSink(staging))
        write_outputs(result, res, staging)
        if hasattr(result.series, "close"):
            result.series.close()
    final = folder.out
    for obs in observers:
        if hasattr(obs, "moved"):
            obs.moved(folder.staging, Path(final))
    result.series = np.load(Path(final) / "timeseries.npz")
    return result


def run_scenario(scn: Scenario, out_dir: Path | None, progress=None) -> tuple[Resolved, RunResult]:
    """Resolve, build, simulate; write the run folder if ``out_dir`` is given. Validation errors
    raise before anything is written."""
    res = resolve(scn)
    setup = build(res)

    def observers(folder):
        if res.cfg.video.enabled and folder is not None:  # [video]: set up before the run
            from blf_mujoco import video

            return (video.recorder_for(setup, folder),)
        return ()

    return res, execute(setup, out_dir, progress, observers)


# ------------------------------------------------------------------------------------- a run's files
def write_outputs(result, res, out_dir: Path, plots: bool = True) -> list[Path]:
    """metrics.json, timeseries.npz (unless the series were streamed there), scenario.toml (resolved)
    and the Fig. 1 panels, into ``out_dir`` (a staging folder: :class:`RunFolder`)."""
    from blf_mujoco.plugins import loaded_plugins
    from blf_mujoco.scenario import needs_line, to_toml

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    p = out_dir / "timeseries.npz"
    if not p.exists():
        with atomic_path(p) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, joint_names=np.array(res.joint_names), **dict(result.series))
    written.append(p)
    written.append(write_atomic(out_dir / "scenario.toml",
                                f"# resolved from {res.scenario.source}\n" + needs_line(loaded_plugins())
                                + to_toml(res.to_dict())))
    if plots and res.cfg.output.plots:
        from blf_mujoco import plots as plotting  # matplotlib only when there are plots

        written += plotting.fig1(result.preview, res, out_dir)
    # last: a folder with metrics.json is a finished run
    written.append(write_json(out_dir / "metrics.json", metrics.jsonable(result.metrics)))
    return written
