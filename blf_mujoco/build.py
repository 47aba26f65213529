"""Building a run: compile the plant and the nominal model, draw what is random, build the
reference and the controller, and reset them at t = 0 (:func:`build` -> :class:`Setup`).

This is the one place that turns a resolved scenario into live objects; every driver (the runner,
compare, sweeps, the environments, the feasibility check) builds through it.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from blf_mujoco import arms, controllers, injection, kernels, learning, plugins
from blf_mujoco.constraints import BoxConstraint
from blf_mujoco.controllers import Controller, ControllerContext
from blf_mujoco.errors import BarrierBreach, ConfigValueError, OutsideDomain
from blf_mujoco.plant import NominalModel, Plant
from blf_mujoco.recording import COUNTERS
from blf_mujoco.references import Reference, ReferenceContext, RefSample, build_reference
from blf_mujoco.scenario import Resolved
from blf_mujoco.views import LOOP_SIGNALS, readonly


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
    streams: tuple  # the disturbance and sensor generators at t = 0 (copied by injection_stream)
    quantum_q: np.ndarray  # (n,) rad, 0: no quantisation
    quantum_qd: np.ndarray  # (n,) rad/s
    delay_ring: np.ndarray  # (actuation_delay + 1, n) N m
    payload: injection.PayloadEvents
    plant_params: dict  # the plant parameters of this run (after [plant.random] draws)
    oracle: NominalModel | None = None

    def injection_stream(self) -> injection.InjectionStream:
        """Disturbances and sensor noise from t = 0, block by block (a fresh one per call: the
        same values every time)."""
        res = self.resolved
        rng_dist, rng_sensor = (copy.deepcopy(g) for g in self.streams)
        return injection.InjectionStream(res.cfg.disturbances, res.cfg.sensor, res.n, res.control_dt,
                                         res.steps, rng_dist, rng_sensor)

    def measured_initial(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_m, q'_m) at t = 0: what the controller measured for its reset."""
        n = self.resolved.n
        blocks = [np.zeros((1, n)) for _ in range(3)]
        self.injection_stream().fill(0, 1, *blocks)
        qm, qdm = np.zeros(n), np.zeros(n)
        kernels.measure(self.q0, self.qd0, blocks[1][0], blocks[2][0], self.quantum_q, self.quantum_qd, qm, qdm)
        return qm, qdm

    def apply_events(self, k: int) -> None:
        """Model changes scheduled at control period k (payload picked up or dropped)."""
        models_ = [self.plant.model] + ([self.oracle.model] if self.oracle is not None else [])
        self.payload.apply(k, models_)


def initial_state(res: Resolved, ref: RefSample, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """q(0), q'(0) of ``[initial]`` (rad, rad/s): as given, or one draw from the run's "initial"
    stream, which depends on the scenario's seed alone (never on the controller): the same draw
    for every controller of a compare or a benchmark cell."""
    init, n = res.cfg.initial, res.n
    if init.random == "none":
        return res.q0, res.qd0
    u = rng.uniform(-1.0, 1.0, size=(2, n))
    if init.random == "around_reference":
        lo_q, hi_q = res.q_center - res.b1, res.q_center + res.b1
        q0 = np.clip(ref.yd + u[0] * np.asarray(init.spread_q, float), lo_q, hi_q)
        qd0 = np.clip(ref.yd_dot + u[1] * np.asarray(init.spread_qd, float), -res.b2, res.b2)
        return q0, qd0
    u *= init.random_fraction
    return res.q_center + u[0] * res.b1, u[1] * res.b2


#: Streams spawned from the run's generator, one per use, so that e.g. adding a disturbance does
#: not change the initial state drawn for the same seed.
_STREAMS = ("initial", "plant", "disturbances", "sensor", "controller")


def _frozen(a) -> np.ndarray:
    """A read-only copy of ``a`` (float)."""
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


def _raised(what: str, kind: str, exc: BaseException) -> ConfigValueError:
    from blf_mujoco.errors import describe_exception

    return ConfigValueError("controller.kind", f"{what} controller {plugins.describe_kind('controllers', kind)} "
                                               f"raised {describe_exception(exc)}")


def check_controller(controller: Controller, n: int, kind: str) -> None:
    """What the loop reads of a controller, checked when it is built (a ConfigValueError on
    controller.kind, not an error at the first step): ``signals`` maps names (not the loop's own
    columns) to float arrays of shape (n,), ``barriers`` maps some of those names to widths > 0,
    one or one per joint."""
    who = f"controller {plugins.describe_kind('controllers', kind)}"
    signals, barriers = getattr(controller, "signals", None), getattr(controller, "barriers", None)
    for attr, value in (("signals", signals), ("barriers", barriers)):
        if not isinstance(value, Mapping):
            raise ConfigValueError("controller.kind", f"{who}: {attr} is {plugins.describe_value(value)}; "
                                   f"expected a dict")
    taken = set(LOOP_SIGNALS) | {"t", *COUNTERS}
    for name, value in signals.items():
        if not isinstance(name, str) or not name or name in taken:
            raise ConfigValueError("controller.kind", f"{who}: signal name {name!r} is not a non-empty string "
                                   f"apart from the loop's own columns ({', '.join(sorted(taken))})")
        if not (isinstance(value, np.ndarray) and value.dtype.kind == "f" and value.shape == (n,)):
            what = (f"an array of {value.dtype} of shape {value.shape}" if isinstance(value, np.ndarray)
                    else plugins.describe_value(value))
            raise ConfigValueError("controller.kind", f"{who}: signals[{name!r}] is {what}; expected a float "
                                   f"array of shape ({n},), one value per joint")
    for name, width in barriers.items():
        if name not in signals:
            raise ConfigValueError("controller.kind", f"{who}: barriers[{name!r}] names no signal; signals: "
                                   f"{', '.join(map(str, signals)) or 'none'}")
        try:
            w = np.broadcast_to(np.asarray(width, dtype=float), (n,))
        except (TypeError, ValueError):
            w = None
        if w is None or not (w > 0).all():
            raise ConfigValueError("controller.kind", f"{who}: barriers[{name!r}] is {plugins.describe_value(width)}; "
                                   f"expected widths > 0, one or {n} (one per joint)")


def reference_context(res: Resolved, model=None) -> ReferenceContext:
    """What the reference builder of ``res`` gets: its joints, control period (s), ``initial.q``
    (rad) and model: ``model`` where the caller compiled it already (:func:`build` passes the
    nominal model), else the nominal compile of the scenario's model, made when a kind first reads
    it (a sinusoid never does) and kept."""
    return ReferenceContext(res.n, res.control_dt, res.q0, model=model,
                            compile_model=lambda: arms.compile_nominal(res.build_spec(), res.cfg.nominal.mass_scale))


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
            return arms.compile_plant(spec, res.tau_d, cfg.sim.timestep, cfg.sim.integrator)

        centry = controllers.get_controller(res.controller.kind)
        try:
            plant_mj = plant_model()
            # Only an oracle controller gets the plant's exact model: a copy of the plant's own
            # compilation (mj_copyModel: the same numbers, its own memory), taken before any step.
            oracle_mj = copy.copy(plant_mj) if centry.oracle else None
            plant = Plant(plant_mj)
        except ValueError as exc:  # MuJoCo refused the plant's model (e.g. a mass below mjMINVAL)
            key = "plant.mass_scale" if drawn["mass_scale"] != 1.0 else "plant"
            raise ConfigValueError(key, f"MuJoCo cannot compile the plant's model: {exc}") from None
        try:  # compiled once per model, parameters and mass scale (phase 2's probe is the scale-1 one)
            nominal = NominalModel(arms.nominal_model(cfg.model.name, res.model_params, cfg.nominal.mass_scale))
        except ValueError as exc:
            raise ConfigValueError("nominal.mass_scale", f"MuJoCo cannot compile the nominal model: {exc}") from None
        # the scenario's model once: the nominal compile above (a cartesian kind's IK runs on it)
        reference = build_reference(res.reference, reference_context(res, nominal.model))
        if cfg.constraints.reference_inside:  # y_d inside the box (else: an infeasible reference, on purpose)
            problems = reference.check(cfg.sim.t_end, res.q_center, res.b1, res.b2)
            if problems:
                raise ConfigValueError(*problems[0])
        oracle = NominalModel(oracle_mj) if oracle_mj is not None else None
        # The box as read-only copies: a controller cannot change the constraints that are scored.
        ctx = ControllerContext(n=n, dt=dt, nominal=nominal, reference=reference,
                                q_center=_frozen(res.q_center), b1=_frozen(res.b1), b2=_frozen(res.b2),
                                tau_d=_frozen(res.tau_d), rng=streams["controller"], oracle=oracle,
                                on_breakdown=cfg.sim.on_breakdown)
        saved = (copy.deepcopy(streams["disturbances"]), copy.deepcopy(streams["sensor"]))
        first = injection.InjectionStream(cfg.disturbances, cfg.sensor, n, dt, K, *saved)  # validates
        try:
            built = centry.build(res.controller, ctx)
        except ConfigValueError:
            raise
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - a plugin's builder: one line, whatever it raised
            raise _raised("the builder of", res.controller.kind, exc) from None
        controller = controllers.CONTROLLERS.check_built(res.controller.kind, built, "controller.kind")
        check_controller(controller, n, res.controller.kind)
    except ConfigValueError as exc:
        raise scn.error(exc.key, exc.message) from None
    sensor = cfg.sensor
    quantum_q = np.broadcast_to(np.asarray(sensor.q_quantum, float), (n,)).copy()
    quantum_qd = np.broadcast_to(np.asarray(sensor.qd_quantum, float), (n,)).copy()
    ref = reference.sample(0.0, RefSample(n))
    qm, qdm = np.zeros(n), np.zeros(n)
    ro_qm, ro_qdm, ro_ref = readonly(qm), readonly(qdm), RefSample(0)
    ro_ref.yd, ro_ref.yd_dot, ro_ref.yd_ddot = readonly(ref.yd), readonly(ref.yd_dot), readonly(ref.yd_ddot)
    noise_q, noise_qd, dist0 = np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n))
    first.fill(0, 1, dist0, noise_q, noise_qd)  # what the controller measures at t = 0
    init = cfg.initial
    tries = 0
    while True:
        q0, qd0 = initial_state(res, ref, streams["initial"])
        plant.reset(q0, qd0)
        kernels.measure(plant.q, plant.qd, noise_q[0], noise_qd[0], quantum_q, quantum_qd, qm, qdm)
        try:
            controller.reset(ro_qm, ro_qdm, ro_ref)  # read-only, as in every compute
            break
        except ConfigValueError as exc:
            raise scn.error(exc.key, exc.message) from None
        except BarrierBreach as b:
            tries += 1
            if init.random != "feasible":
                raise OutsideDomain(scn.source, "initial", f"the initial error {b.signal}(0)[{b.joint}] = "
                                    f"{b.value:.4g} is outside its barrier {b.bound:.4g} (from the initial state, "
                                    f"the reference at t=0 and the controller's gains): the law is undefined "
                                    f"there" + (f" (joint {b.name})" if getattr(b, "name", "") else "")) from None
            if tries >= 10_000:
                raise scn.error("initial.random", "no initial state inside the barriers in 10000 draws "
                                "from the box: widen the barriers or lower random_fraction") from None
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - a plugin's reset: one line, whatever it raised
            err = _raised("reset of", res.controller.kind, exc)
            raise scn.error(err.key, err.message) from None
    constraints = [
        BoxConstraint("q", res.b1, res.q_center),
        BoxConstraint("qd", res.b2),
        BoxConstraint("tau_cmd", res.tau_d),
    ] + [BoxConstraint(name, width, strict=True) for name, width in controller.barriers.items()]
    payload = injection.PayloadEvents(cfg.plant.payload, drawn["payload_mass"], dt, K)
    setup = Setup(res, plant, nominal, reference, controller, rng, constraints,
                  q0=np.array(q0, float), qd0=np.array(qd0, float), streams=saved,
                  quantum_q=quantum_q, quantum_qd=quantum_qd,
                  delay_ring=np.zeros((sensor.actuation_delay + 1, n)), payload=payload,
                  plant_params=drawn, oracle=oracle)
    learning.check(setup)  # [metrics.learning]: refused here, before the run, if it cannot be scored
    return setup
