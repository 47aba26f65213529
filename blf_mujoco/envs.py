"""Scenarios as dm_control environments: any dm_env agent can run on them.

:func:`build_environment` turns a scenario into a :class:`dm_control.rl.control.Environment`:

- :class:`ArmPhysics`, a :class:`dm_control.mujoco.Physics` over the very MjModel/MjData of the
  run's :class:`~blf_mujoco.plant.Plant` (built by :func:`blf_mujoco.runner.build`, so model,
  ctrlrange, timestep and integrator are those of ``blf-mujoco run``). Stepping is the plant's
  own split step (``mj_step2``, then ``mj_step1`` at the new state), the same as dm_control's
  legacy step; the ground truth f(q, q') for scoring comes from the plant.
- :class:`ScenarioTask`, a :class:`dm_control.rl.control.Task` for the reference, the
  constraints, what the scenario injects and the metrics. Observations: ``q``, ``qd`` (as a
  controller measures them: with the scenario's sensor noise and quantisation), ``yd``,
  ``yd_dot``, ``yd_ddot`` (the reference at the current time) and ``t``. The action is the
  commanded torque tau (N m), one per joint, applied after the scenario's actuation delay with its
  disturbance forces; the spec's bounds are tau_d (the motors clamp to them, and the metrics count
  commands beyond them as violations of the torque constraint). Reward: -||q - y_d||^2 (rad^2,
  true q). The episode ends after ``sim.t_end`` (discount 1), or with discount 0 when the
  simulation diverges or the policy returns a non-finite action.

The task records the same time series as the runner, with the same column names, in the same
:class:`~blf_mujoco.runner.Recorder`, and its metrics come from :func:`blf_mujoco.runner.finish`,
the one function that turns a run's records into metrics for the runner too (it calls
:func:`blf_mujoco.metrics.compute`). A plain agent is scored on q, q', tau and e1 = q - y_d.
A policy that is a controller of this package (:class:`ControllerPolicy`) attaches itself to the
task, so that its own signals (e1, e2, e3, f_hat, ...) and barriers are recorded and scored as
well: the metrics then equal those of ``blf-mujoco run`` for the same scenario.

    env = build_environment("scenarios/paper_one_link.toml")
    policy = ControllerPolicy(env)          # the scenario's controller, fed from observations
    dm_control.viewer.launch(env, policy=policy)
    ...
    env.task.result().metrics               # after (or during) an episode
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

import warnings

import numpy as np
from dm_env import specs

with warnings.catch_warnings():
    # dm_control probes GLFW for its renderer on import; headless, GLFW says there is no display.
    warnings.filterwarnings("ignore", message=".*DISPLAY environment variable is missing")
    from dm_control.mujoco import Physics as MjPhysics
    from dm_control.mujoco import wrapper
    from dm_control.rl import control

from blf_mujoco import kernels, runner, scenario
from blf_mujoco.errors import BarrierBreach
from blf_mujoco.plant import Plant
from blf_mujoco.reference import RefSample

#: Observation keys, in order.
OBSERVATIONS = ("q", "qd", "yd", "yd_dot", "yd_ddot", "t")


class ArmPhysics(MjPhysics):
    """dm_control's MuJoCo Physics over a :class:`Plant`'s own model and data.

    Use :meth:`from_plant`. ``set_control`` takes the torque to apply (the task's, after the
    scenario's actuation delay); ``step`` applies it with the scenario's disturbance through
    :meth:`Plant.step` (clamped to ctrlrange, the plant's split step), so that the state after
    each step is that of the runner's loop. Divergence does not raise: the task ends the episode
    and reports it, as the runner does. The plant-side queries the task needs for scoring
    (``true_f``, ``diverged``, ``warnings``) are the plant's.
    """

    @classmethod
    def from_plant(cls, plant: Plant) -> "ArmPhysics":
        physics = cls(wrapper.MjData(plant.data))
        physics.plant = plant
        physics._tau = np.zeros(plant.n)
        physics._disturbance = np.zeros(plant.n)
        physics._hold = False
        return physics

    def set_control(self, control) -> None:
        np.copyto(self._tau, control)

    def set_disturbance(self, force: np.ndarray) -> None:
        """Generalised force (N m) added to the plant over the next step (``[disturbances]``)."""
        np.copyto(self._disturbance, force)

    def hold(self) -> None:
        """Make the next :meth:`step` a no-op (the episode is over: the state stays as recorded)."""
        self._hold = True

    def step(self, nstep: int = 1) -> None:
        if self._hold:
            self._hold = False
            return
        self.plant.step(self._tau, nstep, self._disturbance)

    # Scoring only (the ground truth of the plant): never part of an observation.
    def true_f(self, out: np.ndarray) -> np.ndarray:
        return self.plant.true_f(out)

    def diverged(self) -> str | None:
        return self.plant.diverged()

    def warnings(self) -> dict[str, int]:
        return self.plant.warnings()


class ScenarioTask(control.Task):
    """The reference, constraints, injections and metrics of one scenario (module docstring).

    What the scenario injects is drawn once, when the environment is built (same seed, same
    draws as ``blf-mujoco run``), and replayed in every episode: initial state, sensor noise and
    quantisation (the observation is what a controller measures), actuation delay, disturbance
    forces and payload events.
    """

    def __init__(self, setup: runner.Setup):
        self.setup = setup
        self.resolved = res = setup.resolved
        self.n = n = res.n
        self.dt = res.control_dt
        self.steps = res.steps
        self.reference = setup.reference
        self._ref = RefSample(n)
        self._tau = np.zeros(n)  # N m, commanded (the action)
        self._tau_applied = np.zeros(n)  # N m, after the actuation delay
        self._qm, self._qdm = np.zeros(n), np.zeros(n)  # the measured state (the observation)
        self._f = np.zeros(n)  # rad/s^2, true f (scoring only)
        self._no_noise = np.zeros(n)
        self._event_steps = set(setup.payload.steps())
        model = setup.plant.model  # payload events change it during an episode: restored at reset
        self._body_mass = model.body_mass.copy()
        self._body_inertia = model.body_inertia.copy()
        self._controller = None
        self._rec: runner.Recorder | None = None
        self._k = 0
        self._result: runner.RunResult | None = None

    # ------------------------------------------------------------------ for controller policies
    def attach(self, controller) -> None:
        """Record (and score) ``controller``'s signals in this episode: call it after the reset,
        before the first step; the controller must compute this episode's actions (see
        :class:`ControllerPolicy`). A reset detaches it."""
        self._controller = controller

    def report_stop(self, message: str) -> None:
        """The policy cannot act (e.g. a barrier was reached): the reason of the coming stop."""
        self._pending_stop = message

    # ------------------------------------------------------------------ dm_control.Task
    def _measure(self, physics: ArmPhysics) -> None:
        """q_m, q'_m at the current step, with the scenario's sensor noise and quantisation."""
        su, k = self.setup, self._k
        nq, nqd = (su.noise_q[k], su.noise_qd[k]) if k < self.steps else (self._no_noise, self._no_noise)
        kernels.measure(physics.plant.q, physics.plant.qd, nq, nqd, su.quantum_q, su.quantum_qd,
                        self._qm, self._qdm)

    def initialize_episode(self, physics: ArmPhysics) -> None:
        su = self.setup
        self._physics = physics
        model = physics.plant.model
        model.body_mass[:] = self._body_mass
        model.body_inertia[:] = self._body_inertia
        physics.plant.reset(su.q0, su.qd0)
        su.delay_ring.fill(0.0)
        self._k = 0
        self._rec = None
        self._controller = None  # a controller policy attaches itself anew in each episode
        self._controller_in_episode = None
        self._stop_reason = None
        self._pending_stop = None
        self._diverged = None
        self._result = None
        self.reference.sample(0.0, self._ref)
        self._measure(physics)
        self._wall0 = time.perf_counter()

    def _start_recording(self, physics: ArmPhysics) -> None:
        plant = physics.plant
        sources = {"q": plant.q, "qd": plant.qd, "yd": self._ref.yd, "yd_dot": self._ref.yd_dot,
                   "yd_ddot": self._ref.yd_ddot, "tau_cmd": self._tau, "f": self._f,
                   "q_meas": self._qm, "qd_meas": self._qdm, "tau_applied": self._tau_applied}
        ctrl = self._controller
        if ctrl is not None:
            sources.update(ctrl.signals)
        self._controller_in_episode = ctrl
        self._approx = getattr(ctrl, "approximator", None)
        self._rec = runner.Recorder(self.steps, sources)
        self._counters = {"n_active": np.zeros(self.steps, dtype=np.int64),
                          "n_fields": np.zeros(self.steps, dtype=np.int64)}

    def before_step(self, action, physics: ArmPhysics) -> None:
        if self._rec is None:
            self._start_recording(physics)
        su, k, t = self.setup, self._k, self._k * self.dt
        action = np.asarray(action, dtype=float)
        if action.shape != (self.n,):
            raise ValueError(f"expected an action of shape ({self.n},), got {action.shape}")
        np.copyto(self._tau, action)
        approx = self._approx
        if not np.isfinite(self._tau).all():
            self._tau_applied.fill(np.nan)
            physics.true_f(self._f)
            self._rec.record(k, t)
            if approx is not None:
                self._counters["n_fields"][k] = approx.n_neurons
            self._stop_reason = f"t = {t:.4f} s: {self._pending_stop or 'the action is not finite'}"
            physics.hold()
            return
        kernels.delay(su.delay_ring, k, self._tau, self._tau_applied)
        physics.true_f(self._f)
        self._rec.record(k, t)
        if approx is not None:
            self._counters["n_active"][k] = approx.n_active
            self._counters["n_fields"][k] = approx.n_neurons
        if k in self._event_steps:
            su.apply_events(k)
        physics.set_control(self._tau_applied)
        physics.set_disturbance(su.disturbance[k])

    def after_step(self, physics: ArmPhysics) -> None:
        if self._stop_reason is None:
            self._k += 1
            self._diverged = physics.diverged()
            self._measure(physics)
        self.reference.sample(self._k * self.dt, self._ref)

    def get_observation(self, physics: ArmPhysics) -> collections.OrderedDict:
        ref = self._ref
        return collections.OrderedDict(
            q=self._qm.copy(), qd=self._qdm.copy(), yd=ref.yd.copy(), yd_dot=ref.yd_dot.copy(),
            yd_ddot=ref.yd_ddot.copy(), t=np.array(self._k * self.dt))

    def observation_spec(self, physics: ArmPhysics) -> collections.OrderedDict:
        vec = lambda name: specs.Array((self.n,), np.float64, name=name)  # noqa: E731
        out = collections.OrderedDict((name, vec(name)) for name in OBSERVATIONS[:-1])
        out["t"] = specs.Array((), np.float64, name="t")
        return out

    def action_spec(self, physics: ArmPhysics) -> specs.BoundedArray:
        tau_d = self.resolved.tau_d
        return specs.BoundedArray((self.n,), np.float64, -tau_d, tau_d, name="tau")

    def get_reward(self, physics: ArmPhysics) -> float:
        e1 = physics.plant.q - self._ref.yd
        return -float(e1 @ e1)

    def get_termination(self, physics: ArmPhysics) -> float | None:
        if self._stop_reason is not None or self._diverged:
            self._finish(physics)
            return 0.0
        if self._k >= self.steps:
            self._finish(physics)
            return 1.0
        return None

    # ------------------------------------------------------------------ results
    def _finish(self, physics: ArmPhysics) -> None:
        self._result = self._score(physics)

    def _score(self, physics: ArmPhysics) -> runner.RunResult:
        diverged = self._diverged or physics.diverged()
        result = runner.finish(self.setup, self._rec, self._counters, self._stop_reason, diverged,
                               time.perf_counter() - self._wall0, self._controller_in_episode)
        result.metrics["engine"] = "dm_control"
        return result

    def result(self) -> runner.RunResult:
        """Series and metrics (:func:`runner.finish`) of the last episode, or so far of this one."""
        if self._result is not None:
            return self._result
        if self._rec is None:
            raise RuntimeError("no step of an episode has been taken yet")
        return self._score(self._physics)


def build_environment(scn, overrides: list[str] | None = None) -> control.Environment:
    """A :class:`dm_control.rl.control.Environment` for a scenario (a path, or a loaded
    :class:`~blf_mujoco.scenario.Scenario`); ``overrides`` are ``--set`` style ``key=value``.

    Invalid input raises :class:`~blf_mujoco.errors.ScenarioError`, as for ``blf-mujoco run``.
    """
    if isinstance(scn, (str, Path)):
        scn = scenario.load(scn, overrides)
    elif overrides:
        raise ValueError("overrides apply to a scenario file; pass a path")
    setup = runner.build(scenario.resolve(scn))
    physics = ArmPhysics.from_plant(setup.plant)
    task = ScenarioTask(setup)
    return control.Environment(physics, task, n_sub_steps=setup.resolved.cfg.sim.control_decimation)


class ControllerPolicy:
    """The scenario's controller as a policy: ``policy(time_step) -> tau``.

    It reads only the observation (q, q', the reference and t). At the first step of each episode
    it builds a fresh controller exactly as ``blf-mujoco run`` does (:func:`runner.build`, whose
    own plant it never uses) and attaches it to the task so that its signals are recorded. When
    the control law is undefined (a barrier reached), it reports why to the task and returns a
    NaN torque, which ends the episode as the runner's loop ends.
    """

    def __init__(self, env: control.Environment):
        self.env = env
        self.task: ScenarioTask = env.task
        self.controller = None
        n = self.task.n
        self._ref = RefSample(n)
        self._tau = np.zeros(n)

    def _read(self, obs) -> tuple[np.ndarray, np.ndarray]:
        np.copyto(self._ref.yd, obs["yd"])
        np.copyto(self._ref.yd_dot, obs["yd_dot"])
        np.copyto(self._ref.yd_ddot, obs["yd_ddot"])
        return np.asarray(obs["q"], dtype=float), np.asarray(obs["qd"], dtype=float)

    def __call__(self, time_step) -> np.ndarray:
        obs = time_step.observation
        q, qd = self._read(obs)
        if time_step.first() or self.controller is None:
            # A fresh controller, reset by runner.build with what it measures at t = 0; reset
            # again only if this episode does not start there.
            fresh = runner.build(self.task.resolved)
            self.controller = fresh.controller
            qm0, qdm0 = np.zeros_like(q), np.zeros_like(qd)
            kernels.measure(fresh.q0, fresh.qd0, fresh.noise_q[0], fresh.noise_qd[0], fresh.quantum_q,
                            fresh.quantum_qd, qm0, qdm0)
            if not (np.array_equal(q, qm0) and np.array_equal(qd, qdm0) and float(obs["t"]) == 0.0):
                self.controller.reset(q.copy(), qd.copy(), self._ref)
            self.task.attach(self.controller)
        try:
            self.controller.compute(float(obs["t"]), q, qd, self._ref, self._tau)
        except BarrierBreach as b:
            self.task.report_stop(str(b))
            self._tau.fill(np.nan)
        return self._tau.copy()
