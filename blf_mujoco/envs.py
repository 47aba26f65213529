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
  disturbance forces; the spec's bounds are tau_d (the motors clamp to them; the metrics count
  commands beyond them as saturation, not as a violation). Reward: -||q - y_d||^2 (rad^2,
  true q). The episode ends after ``sim.t_end`` (discount 1), or with discount 0 when the
  simulation diverges or the policy returns a non-finite action.

The task records the same time series as the runner, with the same column names, in the same
:class:`~blf_mujoco.runner.Recorder`, and its metrics come from :func:`blf_mujoco.runner.finish`,
the one function that turns a run's records into metrics for the runner too (it calls
:func:`blf_mujoco.metrics.compute`). A plain agent is scored on q, q', tau and e1 = q - y_d.
A policy that is a controller of this package (:class:`ControllerPolicy`) attaches itself to the
task, so that its own signals (e1, e2, e3, f_hat, ...) and barriers are recorded and scored as
well: the metrics then equal those of ``blf-mujoco run`` for the same scenario.

    env = build_environment("paper_one_link")   # a shipped scenario by name, or a path
    policy = ControllerPolicy(env)          # the scenario's controller, fed from observations
    dm_control.viewer.launch(env, policy=policy)
    ...
    env.task.result().metrics               # after (or during) an episode
"""

from __future__ import annotations

import collections
import time
import warnings
from pathlib import Path

import numpy as np
from dm_env import specs

with warnings.catch_warnings():
    # dm_control probes GLFW for its renderer on import; headless, GLFW says there is no display.
    warnings.filterwarnings("ignore", message=".*DISPLAY environment variable is missing")
    from dm_control.mujoco import Physics as MjPhysics
    from dm_control.mujoco import wrapper
    from dm_control.rl import control

from blf_mujoco import loop, runner, scenario, views
from blf_mujoco.errors import BarrierBreach
from blf_mujoco.plant import Plant
from blf_mujoco.references import RefSample

#: Observation keys, in order.
OBSERVATIONS = ("q", "qd", "yd", "yd_dot", "yd_ddot", "t")


class ArmPhysics(MjPhysics):
    """dm_control's MuJoCo Physics over a :class:`Plant`'s own model and data.

    Use :meth:`from_plant`. The plant is stepped by the task's control step (the loop's own step,
    :mod:`blf_mujoco.loop`: the action after the scenario's actuation delay, clamped to ctrlrange,
    with the scenario's disturbance, the plant's split step), so :meth:`step` does nothing of its
    own: ``Environment.step`` calls the task's ``before_step``, which runs that control step. The
    plant-side queries the task needs for scoring (``true_f``, ``diverged``, ``warnings``) are the
    plant's.
    """

    @classmethod
    def from_plant(cls, plant: Plant) -> "ArmPhysics":
        physics = cls(wrapper.MjData(plant.data))
        physics.plant = plant
        return physics

    def step(self, nstep: int = 1) -> None:
        """No-op: the task's control step has stepped the plant (class docstring)."""

    # Scoring only (the ground truth of the plant): never part of an observation.
    def true_f(self, out: np.ndarray) -> np.ndarray:
        return self.plant.true_f(out)

    def diverged(self) -> str | None:
        return self.plant.diverged()

    def warnings(self) -> dict[str, int]:
        return self.plant.warnings()


class ActionControl:
    """The loop's control phase for an agent: tau_cmd is the action given for this step.

    A controller of this package acting as the policy can be attached before the first step of an
    episode, so that its signals are recorded (and its barriers scored) as in ``blf-mujoco run``.
    """

    mode = 0

    def __init__(self, L: np.ndarray):
        self.L = L
        self.action = np.zeros(L.shape[1])  # N m, set before each step
        self.controller = None
        self.names: tuple[str, ...] = ()
        self.C = np.zeros((0, L.shape[1]))
        self.counts = np.zeros(2, dtype=np.int64)
        self.pending_stop: str | None = None
        self.stop: str | None = None
        self.error: BaseException | None = None
        self.callback = loop.Callback(self._control)

    def attach(self, controller) -> None:
        self.controller = controller
        self.names = tuple(controller.signals)
        self.C = np.zeros((len(self.names), self.L.shape[1]))

    def _control(self, k: int) -> int:
        try:
            if self.pending_stop is not None:
                self.stop, code = self.pending_stop, 1
            elif not np.isfinite(self.action).all():
                self.stop, code = "the action is not finite", 1
            else:
                self.L[loop.LOOP_SIGNALS.index("tau_cmd")] = self.action
                code = 0
            c = self.controller
            if c is not None:
                for row, name in zip(self.C, self.names):
                    row[:] = c.signals[name]
                a = getattr(c, "approximator", None)
                self.counts[0] = a.n_active if (a is not None and code == 0) else 0
                self.counts[1] = a.n_neurons if a is not None else 0
            return code
        except BaseException as exc:  # noqa: BLE001 - a C caller cannot take it: kept, re-raised
            self.error = exc
            return loop.CALLBACK_ERROR

    def stop_reason(self, code: int) -> str:
        return str(self.stop)

    def args(self):
        law, nom, nn = views.PLACEHOLDER
        return self.mode, law, nom, nn, self.callback


class EpisodeResults:
    """The results of an environment's episode, for the dm_control task and the Gymnasium env alike:
    :func:`runner.finish` on the episode's loop (a finished copy while the episode goes on).

    Needs ``_episode_setup``, ``_loop``, ``_control``, ``_wall0`` and ``_result`` (None until the
    episode ends); ``ENGINE`` names the environment in the metrics."""

    ENGINE = "dm_control"

    def _score(self, lp: loop.Loop) -> runner.RunResult:
        result = runner.finish(self._episode_setup, lp, time.perf_counter() - self._wall0, self._control.controller)
        result.metrics["engine"] = self.ENGINE
        return result

    def result(self) -> runner.RunResult:
        """Series and metrics (:func:`runner.finish`) of the last episode, or so far of this one."""
        if self._result is not None:
            return self._result
        if self._loop is None or self._loop.recorder is None:
            raise RuntimeError("no step of an episode has been taken yet")
        return self._score(self._loop.snapshot())  # score a copy: the episode goes on


class ScenarioTask(EpisodeResults, control.Task):
    """The reference, constraints, injections and metrics of one scenario (module docstring).

    Each step is the loop's control step (:mod:`blf_mujoco.loop`, the same code as ``blf-mujoco
    run``) with the action as its control phase. What the scenario injects is the same in every
    episode (same seed, same draws as ``blf-mujoco run``): initial state, sensor noise and
    quantisation (the observation is what a controller measures), actuation delay, disturbance
    forces and payload events.
    """

    def __init__(self, setup):
        self.setup = self._episode_setup = setup
        self.resolved = res = setup.resolved
        self.n = res.n
        self.dt = res.control_dt
        self.steps = res.steps
        self.reference = setup.reference
        model = setup.plant.model  # payload events change it during an episode: restored at reset
        self._body_mass = model.body_mass.copy()
        self._body_inertia = model.body_inertia.copy()
        self._drop_disturbance = not setup.injection_stream().any_disturbance
        self._loop: loop.Loop | None = None
        self._result: runner.RunResult | None = None

    # ------------------------------------------------------------------ for controller policies
    def attach(self, controller) -> None:
        """Record (and score) ``controller``'s signals in this episode: call it after the reset,
        before the first step; the controller must compute this episode's actions (see
        :class:`ControllerPolicy`). A reset detaches it."""
        if self._loop is None or self._loop.k != 0:
            raise RuntimeError("attach a controller after the reset, before the first step")
        self._control.attach(controller)
        self._loop.track(controller)

    def report_stop(self, message: str) -> None:
        """The policy cannot act (e.g. a barrier was reached): the reason of the coming stop."""
        self._control.pending_stop = message

    # ------------------------------------------------------------------ dm_control.Task
    def initialize_episode(self, physics: ArmPhysics) -> None:
        su = self.setup
        self._physics = physics
        model = physics.plant.model
        model.body_mass[:] = self._body_mass
        model.body_inertia[:] = self._body_inertia
        physics.plant.reset(su.q0, su.qd0)
        self._control = ActionControl(loop.signal_table(self.n))
        self._loop = loop.Loop(su, self._control, runner.recorder_factory(su, None, self._drop_disturbance))
        self._loop.observe()
        self._result = None
        self._wall0 = time.perf_counter()

    def before_step(self, action, physics: ArmPhysics) -> None:
        lp = self._loop
        if lp.done:
            return
        np.copyto(self._control.action, np.asarray(action, dtype=float).reshape(self.n))
        lp.step_to(lp.k + 1)

    def after_step(self, physics: ArmPhysics) -> None:
        self._loop.observe()

    def _obs_ref(self) -> tuple[np.ndarray, ...]:
        L, idx = self._loop.L, loop.LOOP_SIGNALS.index
        return tuple(L[idx(name)] for name in ("q_meas", "qd_meas", "yd", "yd_dot", "yd_ddot"))

    def get_observation(self, physics: ArmPhysics) -> collections.OrderedDict:
        q, qd, yd, yd_dot, yd_ddot = self._obs_ref()
        t = (self._loop.k - (1 if self._loop.code else 0)) * self.dt
        return collections.OrderedDict(q=q.copy(), qd=qd.copy(), yd=yd.copy(), yd_dot=yd_dot.copy(),
                                       yd_ddot=yd_ddot.copy(), t=np.array(t))

    def observation_spec(self, physics: ArmPhysics) -> collections.OrderedDict:
        vec = lambda name: specs.Array((self.n,), np.float64, name=name)  # noqa: E731
        out = collections.OrderedDict((name, vec(name)) for name in OBSERVATIONS[:-1])
        out["t"] = specs.Array((), np.float64, name="t")
        return out

    def action_spec(self, physics: ArmPhysics) -> specs.BoundedArray:
        tau_d = self.resolved.tau_d
        return specs.BoundedArray((self.n,), np.float64, -tau_d, tau_d, name="tau")

    def get_reward(self, physics: ArmPhysics) -> float:
        e1 = physics.plant.q - self._obs_ref()[2]
        return -float(e1 @ e1)

    def get_termination(self, physics: ArmPhysics) -> float | None:
        lp = self._loop
        if lp.code != 0 or (lp.k >= self.steps and physics.plant.diverged()):
            self._finish()
            return 0.0
        if lp.k >= self.steps:
            self._finish()
            return 1.0
        return None

    # ------------------------------------------------------------------ results
    def _finish(self) -> None:
        if self._result is None:
            self._loop.finish()
            self._result = self._score(self._loop)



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
    return control.Environment(physics, task, n_sub_steps=1)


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
            qm0, qdm0 = fresh.measured_initial()
            if not (np.array_equal(q, qm0) and np.array_equal(qd, qdm0) and float(obs["t"]) == 0.0):
                self.controller.reset(q.copy(), qd.copy(), self._ref)
            self.task.attach(self.controller)
        try:
            self.controller.compute(float(obs["t"]), q, qd, self._ref, self._tau)
        except BarrierBreach as b:
            self.task.report_stop(str(b))
            self._tau.fill(np.nan)
        return self._tau.copy()
