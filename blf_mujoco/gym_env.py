"""Scenarios as Gymnasium environments: ``gymnasium.make("blf_mujoco/Scenario-v0", scenario=...)``.

Importing this module registers :data:`ENV_ID` (or let Gymnasium import it:
``gymnasium.make("blf_mujoco.gym_env:blf_mujoco/Scenario-v0", scenario=...)``). Each step is the
loop's control step (:mod:`blf_mujoco.loop`, the same code as ``blf-mujoco run`` and the
dm_control environment of :mod:`blf_mujoco.envs`), with the action as its control phase
(:class:`blf_mujoco.envs.ActionControl`); the episode records the runner's series and ends with
the runner's metrics (:func:`blf_mujoco.runner.finish`). See docs/gymnasium.md.

- Observation: a flat float64 Box of 5 n + 1 entries, ``[q, qd, yd, yd_dot, yd_ddot, t]``
  (:data:`OBSERVATIONS`; q, qd as a controller measures them, with the scenario's sensor noise and
  quantisation; the reference at time t). :meth:`ScenarioEnv.split` names the parts.
- Action: the commanded torque tau (N m), a Box of +-tau_d (the motors clamp to tau_d; the metrics
  and the cost count commands beyond it).
- Reward: -||q - y_d||^2 (rad^2) on the true q after the step, y_d at the new time.
- ``info["cost"]``: the number of (constraint, joint) pairs of the state box (q, qd) violated in
  the row this step recorded (the state at the step's start), counted as the metrics count
  ``violations``: over an episode the costs sum to the violations of q and qd.
  ``info["saturated"]``: the joints whose commanded torque was beyond tau_d (the motors clamp it:
  saturation, not a violation; over an episode they sum to ``saturation_steps``).
- Terminated: a barrier reached (the policy reported it, or a non-finite action), the simulation
  diverged or MuJoCo rejected the control; truncated: sim.t_end reached.
- ``info``, at the reset and at every step, has the same keys (:data:`INFO_KEYS`), so that a
  vector env batches every step alike, its autoreset step included: ``metrics`` ({} until the last
  step), ``status`` and ``stop_reason`` (None until the last step) are set when the episode ends.
- ``reset(seed=s)``, s any integer >= 0 as Gymnasium takes it: the episode of scenario seed s
  (``blf-mujoco run --set scenario.seed=s``, which takes every such integer); the first ``reset()``
  without a seed: the scenario's own seed (``blf-mujoco run``); a later one without a seed: a
  scenario seed drawn from ``env.np_random``.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from blf_mujoco import loop, runner, scenario
from blf_mujoco.envs import ActionControl, EpisodeResults
from blf_mujoco.errors import BarrierBreach, ConfigValueError, ScenarioError
from blf_mujoco.references import RefSample

__all__ = ["ENV_ID", "INFO_KEYS", "OBSERVATIONS", "ControllerPolicy", "ScenarioEnv"]

#: The registered id.
ENV_ID = "blf_mujoco/Scenario-v0"

#: The observation's parts, in order (each n long, t a single entry).
OBSERVATIONS = ("q", "qd", "yd", "yd_dot", "yd_ddot", "t")

#: The constraints the cost counts (names in metrics["violations"]) and the signals they bound.
COST_CONSTRAINTS = {"q": "q", "qd": "qd"}

#: The keys of ``info`` at the reset and at every step.
INFO_KEYS = ("t", "cost", "violations", "saturated", "scenario_seed", "status", "stop_reason", "metrics")

_IDX = loop.LOOP_SIGNALS.index
_SEED_BOUND = 2**63 - 1  # scenario seeds drawn for unseeded resets: fit a TOML integer


def _load(scn, overrides: list[str] | None) -> scenario.Scenario:
    if isinstance(scn, scenario.Scenario):
        if not overrides:
            return scn
        source = f"{scn.source} (with --set {' '.join(overrides)})"
        table = scn.to_dict()
        try:
            parsed = [scenario.parse_override(o) for o in overrides]
        except ConfigValueError as exc:
            raise ScenarioError(source, exc.key, exc.message) from None
        except ValueError as exc:
            raise ScenarioError(source, "", str(exc)) from None
        scenario.apply_overrides(table, parsed, source)
        return scenario.from_dict(table, source)
    if isinstance(scn, (str, Path)):
        return scenario.load(scn, overrides)
    raise TypeError(f"scenario: a path, a shipped scenario's name or a blf_mujoco.scenario.Scenario, "
                    f"not {type(scn).__name__}")


def _with_seed(scn: scenario.Scenario, seed: int) -> scenario.Scenario:
    if seed == scn.cfg.scenario.seed:
        return scn
    meta = scn.cfg.scenario.model_copy(update={"seed": seed})
    return dataclasses.replace(scn, cfg=scn.cfg.model_copy(update={"scenario": meta}))


class ScenarioEnv(EpisodeResults, gym.Env):
    """One scenario as a :class:`gymnasium.Env` (module docstring; docs/gymnasium.md).

    ``scenario``: a path, a shipped scenario's name (``"paper_one_link"``) or a loaded
    :class:`~blf_mujoco.scenario.Scenario`; ``overrides``: ``--set`` style ``key=value`` strings.
    Invalid input raises :class:`~blf_mujoco.errors.ScenarioError`, as for ``blf-mujoco run``.
    """

    ENGINE = "gymnasium"

    metadata = {"render_modes": []}

    def __init__(self, scenario, overrides: list[str] | None = None, render_mode: str | None = None):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this environment does not render")
        self.scenario = _load(scenario, list(overrides) if overrides else None)
        self.base_seed = self.scenario.cfg.scenario.seed
        self._setup = None
        self._build(self.base_seed)
        res = self.resolved
        self.n = n = res.n
        self.dt = res.control_dt
        self.steps = res.steps
        tau_d = np.asarray(res.tau_d, dtype=np.float64)
        self.action_space = spaces.Box(-tau_d, tau_d, shape=(n,), dtype=np.float64)
        low = np.full(5 * n + 1, -np.inf)
        high = np.full(5 * n + 1, np.inf)
        low[-1], high[-1] = 0.0, self.steps * self.dt
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.episode = 0  # episodes started (a policy's cue that a new one began)
        self.scenario_seed: int | None = None  # the scenario seed of the current episode
        self._loop: loop.Loop | None = None
        self._control: ActionControl | None = None
        self._result: runner.RunResult | None = None

    # ------------------------------------------------------------------ building
    def _build(self, seed: int) -> None:
        """The run's Setup for scenario seed ``seed`` (kept while the seed stays)."""
        if self._setup is not None and self._setup.resolved.cfg.scenario.seed == seed:
            su = self._setup
            model = su.plant.model  # payload events change it during an episode: restored
            model.body_mass[:] = self._body_mass
            model.body_inertia[:] = self._body_inertia
            return
        su = runner.build(scenario.resolve(_with_seed(self.scenario, seed)))
        self._setup = su
        self.resolved = su.resolved
        self._body_mass = su.plant.model.body_mass.copy()
        self._body_inertia = su.plant.model.body_inertia.copy()
        self._drop_disturbance = not su.injection_stream().any_disturbance

    @property
    def setup(self):
        """The :class:`~blf_mujoco.build.Setup` of the current episode."""
        return self._setup

    # ------------------------------------------------------------------ observations
    def split(self, obs: np.ndarray) -> dict[str, np.ndarray | float]:
        """The named parts of an observation (arrays of n; ``t`` a float)."""
        n = self.n
        obs = np.asarray(obs, dtype=np.float64)
        out: dict[str, np.ndarray | float] = {name: obs[i * n:(i + 1) * n].copy()
                                              for i, name in enumerate(OBSERVATIONS[:-1])}
        out["t"] = float(obs[-1])
        return out

    def _obs(self) -> np.ndarray:
        lp = self._loop
        L = lp.L
        t = (lp.k - (1 if lp.code else 0)) * self.dt
        parts = [L[_IDX(name)] for name in ("q_meas", "qd_meas", "yd", "yd_dot", "yd_ddot")]
        return np.concatenate(parts + [np.array([t])])

    def _saturated(self) -> int:
        """Joints whose command in the row just recorded is beyond tau_d (the metrics' saturation)."""
        tau = self._loop.L[_IDX("tau_cmd")]
        return int(np.count_nonzero(np.abs(tau) > self.resolved.tau_d)) if np.isfinite(tau).all() else 0

    def _cost(self) -> dict[str, int]:
        """(constraint, joint) pairs of q, qd violated in the row just recorded: the metrics'
        rule (blf_mujoco/metrics.py): g = |x - c| - b > 0, rows with a non-finite entry skipped."""
        L = self._loop.L
        out = {key: 0 for key in COST_CONSTRAINTS}
        for con in self._setup.constraints:
            key = next((k for k, v in COST_CONSTRAINTS.items() if v == con.name), None)
            if key is None:
                continue
            x = L[_IDX(con.name)]
            out[key] = int(np.count_nonzero(con.g(x) > 0.0)) if np.isfinite(x).all() else 0
        return out

    # ------------------------------------------------------------------ for controller policies
    def attach(self, controller) -> None:
        """Record (and score) ``controller``'s signals in this episode: call it after the reset,
        before the first step (see :class:`ControllerPolicy`). A reset detaches it."""
        if self._loop is None or self._loop.k != 0:
            raise RuntimeError("attach a controller after the reset, before the first step")
        self._control.attach(controller)
        self._loop.track(controller)

    def report_stop(self, message: str) -> None:
        """The policy cannot act (e.g. a barrier was reached): the next step ends the episode
        with this reason, as the runner's loop ends (no torque applied)."""
        self._control.pending_stop = message

    # ------------------------------------------------------------------ gymnasium.Env
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        first = self.episode == 0
        super().reset(seed=seed)
        if seed is not None:
            s = int(seed)
        elif first:
            s = self.base_seed
        else:
            s = int(self.np_random.integers(0, _SEED_BOUND))
        self._build(s)
        self.scenario_seed = s
        su = self._setup
        su.plant.reset(su.q0, su.qd0)
        self._control = ActionControl(loop.signal_table(self.n))
        self._loop = loop.Loop(su, self._control, runner.recorder_factory(su, None, self._drop_disturbance))
        self._loop.observe()
        self._result = None
        self._wall0 = time.perf_counter()
        self.episode += 1
        return self._obs(), self._info(0.0, {key: 0 for key in COST_CONSTRAINTS}, 0)

    def _info(self, t: float, violations: dict[str, int], saturated: int) -> dict:
        """An info dict with :data:`INFO_KEYS`; the end-of-episode ones are filled in by step()."""
        return {"t": t, "cost": float(sum(violations.values())), "violations": violations, "saturated": saturated,
                "scenario_seed": self.scenario_seed, "status": None, "stop_reason": None, "metrics": {}}

    def step(self, action):
        lp = self._loop
        if lp is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._result is not None or lp.done:
            raise gym.error.ResetNeeded("the episode has ended: call reset()")
        np.copyto(self._control.action, np.asarray(action, dtype=np.float64).reshape(self.n))
        lp.step_to(lp.k + 1)
        violations = self._cost()
        saturated = self._saturated()
        lp.observe()
        obs = self._obs()
        e1 = self._setup.plant.q - lp.L[_IDX("yd")]
        reward = -float(e1 @ e1)
        terminated = lp.code != 0 or (lp.k >= self.steps and bool(self._setup.plant.diverged()))
        truncated = not terminated and lp.k >= self.steps
        info = self._info((lp.k - 1) * self.dt, violations, saturated)
        if terminated or truncated:
            lp.finish()
            self._result = self._score(lp)
            info["metrics"] = copy.deepcopy(self._result.metrics)
            info["status"] = self._result.status
            info["stop_reason"] = self._result.stop_reason
        return obs, reward, bool(terminated), bool(truncated), info

    def render(self):
        return None

    @property
    def _episode_setup(self):  # for envs.EpisodeResults (the Setup is rebuilt when the seed changes)
        return self._setup


class ControllerPolicy:
    """The scenario's controller as a policy: ``policy(obs) -> tau``.

    It reads only the observation. At the first step of each episode it builds a fresh controller
    exactly as ``blf-mujoco run`` does (:func:`runner.build` of the episode's resolved scenario,
    whose own plant it never uses) and attaches it to the environment so that its signals are
    recorded and scored. When the control law is undefined (a barrier reached), it reports why and
    returns a NaN torque, which ends the episode (terminated) as the runner's loop ends.
    """

    def __init__(self, env: gym.Env):
        self.env: ScenarioEnv = env.unwrapped
        self.controller = None
        self._episode = None
        n = self.env.n
        self._ref = RefSample(n)
        self._tau = np.zeros(n)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        e = self.env
        o = e.split(obs)
        q, qd, t = o["q"], o["qd"], o["t"]
        np.copyto(self._ref.yd, o["yd"])
        np.copyto(self._ref.yd_dot, o["yd_dot"])
        np.copyto(self._ref.yd_ddot, o["yd_ddot"])
        if self._episode != e.episode:
            self._episode = e.episode
            fresh = runner.build(e.resolved)
            self.controller = fresh.controller
            qm0, qdm0 = fresh.measured_initial()
            if not (np.array_equal(q, qm0) and np.array_equal(qd, qdm0) and t == 0.0):
                self.controller.reset(q.copy(), qd.copy(), self._ref)
            e.attach(self.controller)
        try:
            self.controller.compute(t, q, qd, self._ref, self._tau)
        except BarrierBreach as b:
            e.report_stop(str(b))
            self._tau.fill(np.nan)
        return self._tau.copy()


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="blf_mujoco.gym_env:ScenarioEnv")
