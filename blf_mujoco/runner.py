"""The closed loop: build a resolved scenario, simulate it, record, and write the outputs.

Per control period k (t = k dt_c):
    1. sample the reference y_d(t), y_d'(t), y_d''(t)
    2. the controller computes tau from (t, q, q', reference) and advances its own states
    3. the plant's ground truth f(q, q') is read for scoring
    4. the row k of every recorded signal is written (preallocated arrays)
    5. the plant applies tau (clamped to ctrlrange by MuJoCo) for ``control_decimation`` steps

A run ends early when the controller's barrier is crossed (status "breached": the BLF law is
undefined there; the last row holds the state at the breach, with NaN torque since none was
applied) or when the simulation diverges (status "diverged"; rows from the first non-finite one
on are dropped). Both keep their logs.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blf_mujoco import controllers, injection, kernels, metrics, models
from blf_mujoco.constraints import BoxConstraint
from blf_mujoco.controllers import Controller, ControllerContext
from blf_mujoco.controllers.blf import breach_from_code
from blf_mujoco.errors import BarrierBreach, ConfigValueError
from blf_mujoco.plant import NominalModel, Plant
from blf_mujoco.reference import Reference, RefSample, Setpoint, Sinusoid
from blf_mujoco.scenario import Resolved, Scenario, resolve, to_toml

#: Exit codes of ``blf-mujoco run`` by status.
EXIT_CODES = {"ok": 0, "breached": 3, "diverged": 4}

_DIVERGENCE_CHECK_EVERY = 50  # control periods between checks of MuJoCo's divergence warnings


def build_reference(cfg) -> Reference:
    if cfg.kind == "sinusoid":
        return Sinusoid(cfg.amplitude, cfg.omega, cfg.phase, cfg.offset)
    return Setpoint(cfg.value)


@dataclass
class Setup:
    """Everything one run needs, built and reset at t = 0."""

    resolved: Resolved
    plant: Plant
    nominal: NominalModel
    reference: Reference
    controller: Controller
    rng: np.random.Generator
    constraints: list[BoxConstraint]
    # What is injected (blf_mujoco/injection.py), drawn before the run:
    q0: np.ndarray  # rad, the initial state used (drawn when initial.random is set)
    qd0: np.ndarray  # rad/s
    disturbance: np.ndarray  # (steps, n) N m, added to the plant as qfrc_applied
    noise_q: np.ndarray  # (steps, n) rad, measurement noise on q
    noise_qd: np.ndarray  # (steps, n) rad/s, on q'
    quantum_q: np.ndarray  # (n,) rad, 0: no quantisation
    quantum_qd: np.ndarray  # (n,) rad/s
    delay_ring: np.ndarray  # (actuation_delay + 1, n) N m
    payload: injection.PayloadEvents
    plant_params: dict  # the plant parameters of this run (after [plant.random] draws)
    oracle: NominalModel | None = None

    def apply_events(self, k: int) -> None:
        """Model changes scheduled at control period k (payload picked up or dropped)."""
        models_ = [self.plant.model] + ([self.oracle.model] if self.oracle is not None else [])
        self.payload.apply(k, models_)


#: Streams spawned from the run's generator, one per use, so that e.g. adding a disturbance does
#: not change the initial state drawn for the same seed.
_STREAMS = ("initial", "plant", "disturbances", "sensor", "controller")


def build(res: Resolved) -> Setup:
    """Compile plant and nominal model, draw what is random, build reference and controller, reset
    them at t = 0.

    Raises :class:`~blf_mujoco.errors.ScenarioError` for conditions only visible here (a
    controller's parameters against the model, initial errors outside the barriers).
    """
    scn, cfg = res.scenario, res.cfg
    n, K, dt = res.n, res.steps, res.control_dt
    rng = np.random.default_rng(cfg.scenario.seed)
    streams = dict(zip(_STREAMS, rng.spawn(len(_STREAMS))))
    try:
        drawn = injection.draw_plant(cfg.plant, n, streams["plant"])

        def plant_model():
            spec = res.build_spec()
            injection.apply_plant_error(spec, cfg.plant, drawn)
            return models.compile_plant(spec, res.tau_d, cfg.sim.timestep, cfg.sim.integrator)

        plant = Plant(plant_model())
        nominal = NominalModel(models.compile_nominal(res.build_spec(), cfg.nominal.mass_scale))
        reference = build_reference(cfg.reference)
        centry = controllers.get_controller(res.controller.kind)
        # Only an oracle controller gets the plant's exact model, compiled from the same spec.
        oracle = NominalModel(plant_model()) if centry.oracle else None
        ctx = ControllerContext(n=n, dt=dt, nominal=nominal, reference=reference,
                                q_center=res.q_center, b1=res.b1, b2=res.b2, tau_d=res.tau_d,
                                rng=streams["controller"], oracle=oracle)
        disturbance = injection.disturbance_series(cfg.disturbances, n, dt, K, streams["disturbances"])
        noise_q, noise_qd = injection.sensor_noise(cfg.sensor, n, K, streams["sensor"])
        controller = centry.build(res.controller, ctx)
    except ConfigValueError as exc:
        raise scn.error(exc.key, exc.message) from None
    sensor = cfg.sensor
    quantum_q = np.broadcast_to(np.asarray(sensor.q_quantum, float), (n,)).copy()
    quantum_qd = np.broadcast_to(np.asarray(sensor.qd_quantum, float), (n,)).copy()
    ref = reference.sample(0.0, RefSample(n))
    qm, qdm = np.zeros(n), np.zeros(n)
    init = cfg.initial
    tries = 0
    while True:
        if init.random == "none":
            q0, qd0 = res.q0, res.qd0
        else:
            u = streams["initial"].uniform(-1.0, 1.0, size=(2, n)) * init.random_fraction
            q0, qd0 = res.q_center + u[0] * res.b1, u[1] * res.b2
        plant.reset(q0, qd0)
        kernels.measure(plant.q, plant.qd, noise_q[0], noise_qd[0], quantum_q, quantum_qd, qm, qdm)
        try:
            controller.reset(qm, qdm, ref)
            break
        except ConfigValueError as exc:
            raise scn.error(exc.key, exc.message) from None
        except BarrierBreach as b:
            tries += 1
            if init.random != "feasible":
                raise scn.error("initial", f"the initial error {b.signal}(0)[{b.joint}] = {b.value:.4g} "
                                f"is outside its barrier {b.bound:.4g} (from initial.q/qd, the reference "
                                f"at t=0 and controller gains)") from None
            if tries >= 10_000:
                raise scn.error("initial.random", "no initial state inside the barriers in 10000 draws "
                                "from the box: widen the barriers or lower random_fraction") from None
    constraints = [
        BoxConstraint("q", res.b1, res.q_center),
        BoxConstraint("qd", res.b2),
        BoxConstraint("tau_cmd", res.tau_d),
    ] + [BoxConstraint(name, width, strict=True) for name, width in controller.barriers.items()]
    payload = injection.PayloadEvents(cfg.plant.payload, drawn["payload_mass"], dt, K)
    return Setup(res, plant, nominal, reference, controller, rng, constraints,
                 q0=np.array(q0, float), qd0=np.array(qd0, float), disturbance=disturbance,
                 noise_q=noise_q, noise_qd=noise_qd, quantum_q=quantum_q, quantum_qd=quantum_qd,
                 delay_ring=np.zeros((sensor.actuation_delay + 1, n)), payload=payload,
                 plant_params=drawn, oracle=oracle)


class Recorder:
    """Preallocated (steps, n) arrays, one per signal, filled row by row from live views."""

    def __init__(self, steps: int, sources: dict[str, np.ndarray]):
        self.t = np.zeros(steps)
        self.buffers = {name: np.zeros((steps,) + np.shape(src)) for name, src in sources.items()}
        self._pairs = [(src, self.buffers[name]) for name, src in sources.items()]
        self.rows = 0

    def record(self, k: int, t: float) -> None:
        self.t[k] = t
        for src, buf in self._pairs:
            buf[k] = src
        self.rows = k + 1

    def series(self, rows: int | None = None) -> dict[str, np.ndarray]:
        rows = self.rows if rows is None else rows
        out = {"t": self.t[:rows]}
        out.update({name: buf[:rows] for name, buf in self.buffers.items()})
        return out


@dataclass
class RunResult:
    status: str  # "ok", "breached", "diverged"
    stop_reason: str | None
    series: dict[str, np.ndarray]
    metrics: dict
    warnings: dict[str, int] = field(default_factory=dict)


class Observer:
    """Called every ``every`` control periods, after the step (e.g. a video recorder).

    ``__call__(k, t, setup)`` runs after control period k has been applied, i.e. with the plant at
    time t = (k + 1) dt. Observers must not change the plant or the controller. ``close()`` is
    called once when the run ends, however it ends.
    """

    every: int = 1

    def __call__(self, k: int, t: float, setup: "Setup") -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass


def engine_for(setup: Setup) -> str:
    """"compiled" or "python", from ``sim.engine`` and what the compiled loop supports."""
    from blf_mujoco import fast

    wanted = setup.resolved.cfg.sim.engine
    reason = fast.eligible(setup)
    if wanted == "compiled" and reason:
        raise setup.resolved.scenario.error("sim.engine", f"'compiled' is not available: {reason}")
    return "python" if wanted == "python" or reason else "compiled"


def simulate(setup: Setup, progress: Callable[[int], None] | None = None,
             observers: tuple[Observer, ...] = ()) -> RunResult:
    """Run the closed loop from t = 0 to sim.t_end (or an early stop).

    Both engines run the same kernels in the same order and fill the same buffers; the compiled
    one runs whole chunks of control periods without returning to Python (it stops at each
    progress tick and observer call).
    """
    res, plant, controller, reference = setup.resolved, setup.plant, setup.controller, setup.reference
    n, dt, K = res.n, res.control_dt, res.steps
    substeps = res.cfg.sim.control_decimation
    ref = RefSample(n)
    tau = np.zeros(n)  # N m, commanded
    tau_applied = np.zeros(n)  # N m, after the actuation delay (before ctrlrange clamping)
    f = np.zeros(n)  # rad/s^2, true f (scoring only)
    q, qd = plant.q, plant.qd  # the true state (scoring)
    qm, qdm = np.zeros(n), np.zeros(n)  # what the controller measures
    dist, nq, nqd = setup.disturbance, setup.noise_q, setup.noise_qd
    quant_q, quant_qd, ring = setup.quantum_q, setup.quantum_qd, setup.delay_ring
    event_steps = set(setup.payload.steps())
    sources = {"q": q, "qd": qd, "yd": ref.yd, "yd_dot": ref.yd_dot, "yd_ddot": ref.yd_ddot,
               "tau_cmd": tau, "f": f, "q_meas": qm, "qd_meas": qdm, "tau_applied": tau_applied}
    sources.update(controller.signals)
    rec = Recorder(K, sources)
    n_active = np.zeros(K, dtype=np.int64)
    n_fields = np.zeros(K, dtype=np.int64)
    approx = getattr(controller, "approximator", None)
    engine = engine_for(setup)

    if engine == "compiled":
        from blf_mujoco import fast

        loop = fast.CompiledLoop(setup, rec, tau, tau_applied, f, ref, qm, qdm, n_active, n_fields)
        loop.run(0, 0)  # compile (first use in a process) outside the timed loop

    stop_reason = None
    diverged = None
    wall0 = time.perf_counter()
    try:
        if engine == "compiled":
            k = 0
            while k < K:
                if k in event_steps:
                    setup.apply_events(k)
                nxt = min([K, (k // 1000 + 1) * 1000] + [e for e in event_steps if e > k]
                          + [(k // o.every + (1 if k % o.every else 0)) * o.every + 1 for o in observers])
                rows, code = loop.run(k, nxt)
                rec.rows = rows
                if code > 0:
                    b = breach_from_code(code, controller)
                    stop_reason = f"t = {(rows - 1) * dt:.4f} s: {b}"
                    break
                if code < 0:
                    diverged = plant.diverged() or "non-finite state"
                    break
                diverged = plant.diverged()
                if diverged:
                    break
                for obs in observers:
                    if (rows - 1) % obs.every == 0:
                        obs(rows - 1, rows * dt, setup)
                if progress is not None:
                    progress(rows)
                k = rows
        else:
            for k in range(K):
                t = k * dt
                reference.sample(t, ref)
                kernels.measure(q, qd, nq[k], nqd[k], quant_q, quant_qd, qm, qdm)
                try:
                    controller.compute(t, qm, qdm, ref, tau)
                except BarrierBreach as b:
                    tau.fill(np.nan)
                    tau_applied.fill(np.nan)
                    plant.true_f(f)
                    rec.record(k, t)
                    if approx is not None:
                        n_fields[k] = approx.n_neurons
                    stop_reason = f"t = {t:.4f} s: {b}"
                    break
                kernels.delay(ring, k, tau, tau_applied)
                plant.true_f(f)
                rec.record(k, t)
                if approx is not None:
                    n_active[k] = approx.n_active
                    n_fields[k] = approx.n_neurons
                if k in event_steps:
                    setup.apply_events(k)
                plant.step(tau_applied, substeps, dist[k])
                if k % _DIVERGENCE_CHECK_EVERY == 0:
                    diverged = plant.diverged()
                    if diverged:
                        break
                if progress is not None and k % 1000 == 0:
                    progress(k)
                for obs in observers:
                    if k % obs.every == 0:
                        obs(k, (k + 1) * dt, setup)
    finally:
        for obs in observers:
            obs.close()
    diverged = diverged or plant.diverged()
    wall = time.perf_counter() - wall0
    result = finish(setup, rec, {"n_active": n_active, "n_fields": n_fields}, stop_reason, diverged,
                    wall, controller)
    result.metrics["engine"] = engine
    if approx is not None and approx.n_neurons > 0 and wall > 0:
        nn_s = loop.nn_time_s if engine == "compiled" else getattr(controller, "nn_time_ns", 0) * 1e-9
        result.metrics["nn_time_share"] = nn_s / wall  # share of the closed loop's wall time in the NN
    return result


def finish(setup: Setup, rec: Recorder, counters: dict[str, np.ndarray], stop_reason: str | None,
           diverged: str | None, wall: float, controller: Controller | None) -> RunResult:
    """Series and metrics of a finished run from its records: the one path from records to
    metrics, for both engines and for the dm_control task (:mod:`blf_mujoco.envs`).

    ``counters`` are per-step integer columns (full length; cut to the rows kept). A diverged
    run keeps the rows before its first non-finite state. ``controller`` (None for an agent that
    is not one of ours) gives the summary.
    """
    res, plant, reference = setup.resolved, setup.plant, setup.reference
    dt = res.control_dt
    rows = rec.rows
    series = rec.series(rows)
    if diverged:
        finite = np.isfinite(series["q"]).all(axis=1) & np.isfinite(series["qd"]).all(axis=1)
        rows = int(np.argmin(finite)) if not finite.all() else rows
        series = rec.series(rows)
        stop_reason = f"t = {rows * dt:.4f} s: simulation diverged ({diverged})"
    for name, column in counters.items():
        series[name] = column[:rows]
    series["tau"] = np.clip(series.get("tau_applied", series["tau_cmd"]), plant.tau_lo, plant.tau_hi)
    if np.any(setup.disturbance):
        series["disturbance"] = setup.disturbance[:rows]
    m = metrics.compute(
        series, setup.constraints, settle_time=res.cfg.metrics.settle_time, dt=dt, steps_planned=res.steps,
        stop_reason=stop_reason, diverged=bool(diverged), wall_time_s=wall,
        controller_summary=controller.summary() if controller is not None else {},
        warnings=plant.warnings(), period=reference.period())
    return RunResult(m["status"], stop_reason, series, m, plant.warnings())


def write_outputs(result: RunResult, res: Resolved, out_dir: Path, plots: bool = True) -> list[Path]:
    """metrics.json, timeseries.npz, scenario.toml (resolved) and the Fig. 1 panels."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    p = out_dir / "metrics.json"
    p.write_text(json.dumps(metrics.jsonable(result.metrics), indent=2) + "\n")
    written.append(p)
    p = out_dir / "timeseries.npz"
    np.savez_compressed(p, joint_names=np.array(res.joint_names), **result.series)
    written.append(p)
    p = out_dir / "scenario.toml"
    p.write_text(f"# resolved from {res.scenario.source}\n" + to_toml(res.to_dict()))
    written.append(p)
    if plots and res.cfg.output.plots:
        from blf_mujoco import plots as plotting

        written += plotting.fig1(result.series, res, out_dir)
    return written


def run_scenario(scn: Scenario, out_dir: Path | None, progress=None) -> tuple[Resolved, RunResult]:
    """Resolve, build, simulate; write outputs if ``out_dir`` is given. Validation errors raise
    before anything is written."""
    res = resolve(scn)
    setup = build(res)
    observers = ()
    if res.cfg.video.enabled and out_dir is not None:  # [video]: set up before the run
        from blf_mujoco import video

        observers = (video.recorder_for(setup, out_dir),)
    result = simulate(setup, progress, observers)
    if out_dir is not None:
        write_outputs(result, res, out_dir)
    return res, result
