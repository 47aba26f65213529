"""Scenarios as Gymnasium environments: the API checker passes, the paper controller as a policy
scores as the runner, the cost counts the constraint violations, seeded episodes replay."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
from same_run import TIMING, assert_same_run

from blf_mujoco import runner, scenario
from blf_mujoco.errors import ScenarioError

gym = pytest.importorskip("gymnasium")  # a dependency of blf_mujoco.gym_env only
check_env = pytest.importorskip("gymnasium.utils.env_checker").check_env
gym_env = pytest.importorskip("blf_mujoco.gym_env")

_SHORT = ["sim.t_end=0.3", "metrics.settle_time=0.1"]


def _make(name="paper_one_link", overrides=()):
    return gym.make(gym_env.ENV_ID, scenario=name, overrides=list(overrides))


def _episode(env, policy, seed=None):
    obs, info = env.reset(seed=seed)
    steps = []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        steps.append((reward, terminated, truncated, info))
        if terminated or truncated:
            return steps


def _runner(name, overrides):
    _, result = runner.run_scenario(scenario.load(name, overrides), None)
    return result


def test_registered_and_passes_the_gymnasium_checker():
    env = _make(overrides=_SHORT)
    assert env.spec.id == gym_env.ENV_ID and isinstance(env.unwrapped, gym_env.ScenarioEnv)
    with warnings.catch_warnings():
        # Documented choices: the action is in N m (+-tau_d, not [-1, 1]); q, qd, y_d unbounded.
        warnings.filterwarnings("ignore", message=".*(normalized space|infinity)")
        check_env(env.unwrapped)
    # The module:id form imports the module itself.
    assert gym.make("blf_mujoco.gym_env:" + gym_env.ENV_ID, scenario="paper_one_link",
                    overrides=_SHORT).unwrapped.n == 1


def test_spaces_observation_and_a_constant_out_of_bounds_action():
    env = _make(overrides=_SHORT)
    u = env.unwrapped
    assert env.action_space == gym.spaces.Box(-10.0, 10.0, (1,), np.float64)
    assert env.observation_space.shape == (5 * 1 + 1,) and env.observation_space.dtype == np.float64
    obs, info = env.reset()
    assert obs in env.observation_space and info["scenario_seed"] == 0
    o = u.split(obs)
    assert list(o) == list(gym_env.OBSERVATIONS)
    np.testing.assert_array_equal(o["q"], [0.2])
    np.testing.assert_array_equal(o["qd"], [0.2])
    np.testing.assert_allclose(o["yd"], [0.5])  # 0.5 cos(0.2 t) at t = 0
    assert o["t"] == 0.0
    # Beyond tau_d: commanded, clamped by the motor: saturation at every step (not a cost), and q'
    # leaves its box (|q'| > b2 = 1 rad/s) on the way: that is the cost.
    steps = _episode(env, lambda obs: np.array([12.0]))
    assert len(steps) == 300
    assert all(info["saturated"] == 1 and info["cost"] == sum(info["violations"].values()) for *_, info in steps)
    assert set(steps[0][3]["violations"]) == {"q", "qd"} and steps[-1][3]["cost"] >= 1
    reward, terminated, truncated, info = steps[-1]
    assert truncated and not terminated  # t_end; a plain agent's violations do not end it
    m = info["metrics"]
    assert info["status"] == m["status"] == "violated" and m["engine"] == "gymnasium"
    assert m["saturation_steps"] == [300] and m["max_abs_tau"] == [12.0] and m["violations"]["qd"][0] > 0
    assert sum(info["saturated"] for *_, info in steps) == m["saturation_steps"][0]
    for key in ("q", "qd"):
        assert sum(info["violations"][key] for *_, info in steps) == m["violations"][key][0]
    np.testing.assert_array_equal(u.result().series["tau"], 10.0)  # what the motor applied
    e1 = u.setup.plant.q - u.split(u._obs())["yd"]
    assert reward == pytest.approx(-float(e1 @ e1))
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(1))
    # Within the bounds: no cost.
    steps = _episode(env, lambda obs: np.array([0.5]))
    assert all(info["cost"] == 0.0 for *_, info in steps)


@pytest.mark.parametrize("name, overrides", [
    ("paper_one_link", ["sim.t_end=2.5"]),  # runs to the end: truncated
    ("paper_one_link", ["sim.t_end=5", "constraints.tau_d=2.0"]),  # torque-starved: e2 reaches its barrier at t = 0.075 s
    ("two_link_sine", ["sim.t_end=0.5", "metrics.settle_time=0.1"]),  # two joints: the observation's layout
])
def test_paper_controller_as_policy_gives_the_runners_series_and_metrics(name, overrides):
    env = _make(name, overrides)
    steps = _episode(env, gym_env.ControllerPolicy(env))
    r_env, r_run = env.unwrapped.result(), _runner(name, overrides)
    assert len(steps) == len(r_run.series["t"])
    assert_same_run(r_env, r_run)
    assert r_env.metrics["violations"].keys() == {"q", "qd"}
    assert r_env.metrics["barrier_violations"].keys() == {"e1", "e2", "e3"}
    *_, (reward, terminated, truncated, info) = steps
    assert (terminated, truncated) == ((False, True) if r_run.status == "ok" else (True, False))
    assert info["status"] == r_run.status and info["stop_reason"] == r_run.stop_reason
    np.testing.assert_equal({k: v for k, v in info["metrics"].items() if k not in TIMING},
                            {k: v for k, v in r_run.metrics.items() if k not in TIMING})
    # Over the episode the costs sum to the metrics' violations of the box (q, qd).
    total = sum(sum(r_run.metrics["violations"][k]) for k in ("q", "qd"))
    assert sum(s[3]["cost"] for s in steps) == total
    assert all(s[3]["cost"] >= 0 for s in steps)
    if r_run.status == "breakdown":  # the law was undefined: the episode ends there (terminated)
        assert sum(s[3]["saturated"] for s in steps) > 0  # |tau_cmd| > 2 N m before the breach: saturation
        assert "e2" in info["stop_reason"] and info["metrics"]["breakdown_time"] is not None
        assert not any(s[1] for s in steps[:-1])  # terminated only at the breach


def test_seeds_replay_episodes_and_match_the_runner_with_that_seed():
    # Sensor noise, white disturbance, delay: what the scenario draws depends on its seed (7).
    overrides = ["sim.t_end=0.5", "metrics.settle_time=0.1", "plant.payload.t_on=0.2"]
    env = _make("paper_one_link_stress", overrides)
    policy = gym_env.ControllerPolicy(env)
    _episode(env, policy)  # the first unseeded reset: the scenario's own seed, the runner's run
    assert env.unwrapped.scenario_seed == 7
    assert_same_run(env.unwrapped.result(), _runner("paper_one_link_stress", overrides))
    _episode(env, policy, seed=5)
    five = env.unwrapped.result()
    assert_same_run(five, _runner("paper_one_link_stress", overrides + ["scenario.seed=5"]))
    _episode(env, policy, seed=6)
    assert not np.array_equal(env.unwrapped.result().series["q_meas"], five.series["q_meas"])
    _episode(env, policy, seed=5)  # the same seed: the same episode (the payload mass restored)
    assert_same_run(env.unwrapped.result(), five)
    # Unseeded resets after a seeded one draw their scenario seeds from env.np_random: reproducible.
    drawn = []
    for _ in range(2):
        env.reset(seed=11)
        drawn.append([env.reset()[1]["scenario_seed"], env.reset()[1]["scenario_seed"]])
    assert drawn[0] == drawn[1] and drawn[0][0] != drawn[0][1]


def test_scenario_arguments_and_errors(root):
    path = root / "scenarios" / "paper_one_link.toml"
    scn = scenario.load(path)
    for arg in (path, str(path), "paper_one_link", scn):
        env = gym_env.ScenarioEnv(arg, overrides=["sim.t_end=0.3", "metrics.settle_time=0.1", "constraints.tau_d=3"])
        assert env.steps == 300 and env.action_space.high.tolist() == [3.0]
    with pytest.raises(ScenarioError, match="initial"):
        gym_env.ScenarioEnv("paper_one_link", ["initial.q=0.9"])
    with pytest.raises(ScenarioError, match="initial"):
        gym_env.ScenarioEnv(scn, ["initial.q=0.9"])
    with pytest.raises(TypeError):
        gym_env.ScenarioEnv(3)


def test_a_seed_beyond_int64_replays_with_the_documented_set():
    # Gymnasium takes any integer >= 0; scenario.seed (and so --set scenario.seed=...) takes it too.
    overrides = ["sim.t_end=0.3", "metrics.settle_time=0.1"]
    env = _make("paper_one_link_stress", overrides)
    policy = gym_env.ControllerPolicy(env)
    _episode(env, policy, seed=2**64)
    assert env.unwrapped.scenario_seed == 2**64
    big = env.unwrapped.result()
    assert_same_run(big, _runner("paper_one_link_stress", overrides + ["scenario.seed=18446744073709551616"]))
    _, info = env.reset(seed=2**64 + 1)
    assert info["scenario_seed"] == 2**64 + 1
    _episode(env, policy, seed=2**64 + 1)
    assert not np.array_equal(env.unwrapped.result().series["q_meas"], big.series["q_meas"])


def test_every_info_has_the_same_keys_and_a_vector_env_loop_crosses_its_autoreset():
    env = _make(overrides=["sim.t_end=0.05", "metrics.settle_time=0.01"])
    _, info = env.reset(seed=3)
    assert tuple(info) == gym_env.INFO_KEYS and info["cost"] == 0.0 and info["metrics"] == {}
    assert info["violations"] == {"q": 0, "qd": 0} and info["saturated"] == 0 and info["status"] is None
    steps = _episode(env, lambda obs: np.array([12.0]))  # beyond tau_d: saturated at every step
    assert all(tuple(s[3]) == gym_env.INFO_KEYS for s in steps)
    assert all(s[3]["status"] is None and s[3]["metrics"] == {} for s in steps[:-1])
    assert steps[-1][3]["status"] == "ok" and steps[-1][3]["metrics"]["steps"] == 50  # 0.05 s: still in the box
    # A SyncVectorEnv autoresets both envs at step 50 (NEXT_STEP mode): that step's info is the
    # resets' and still has every key (it had no "cost" before).
    vec = gym.vector.SyncVectorEnv([lambda: _make(overrides=["sim.t_end=0.05", "metrics.settle_time=0.01"])] * 2)
    vec.reset(seed=0)
    costs, saturated, ends = [], [], 0
    for _ in range(120):
        _, _, terminated, truncated, infos = vec.step(np.full((2, 1), 12.0))
        assert set(gym_env.INFO_KEYS) <= set(infos), sorted(infos)
        costs.append(infos["cost"].tolist())
        saturated.append(infos["saturated"].tolist())
        ends += int(terminated.any() or truncated.any())
    assert ends == 2 and saturated[50] == [0, 0] and saturated[0] == [1, 1]  # step 50: the autoreset
    assert costs[50] == [0.0, 0.0]
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(normalized space|infinity)")
        check_env(env.unwrapped)


def test_the_module_id_form_imports_the_package_itself_in_a_fresh_process():
    # Gymnasium 1.x loads no plugins from entry points (its registry holds only what was imported):
    # "blf_mujoco.gym_env:blf_mujoco/Scenario-v0" makes gymnasium.make import the module.
    code = ("import sys, gymnasium as gym\n"
            "assert not any(m.startswith('blf_mujoco') for m in sys.modules)\n"
            "env = gym.make('blf_mujoco.gym_env:blf_mujoco/Scenario-v0', scenario='paper_one_link',\n"
            "               overrides=['sim.t_end=0.01', 'metrics.settle_time=0'])\n"
            "obs, info = env.reset()\n"
            "print(env.spec.id, env.unwrapped.n, sorted(info))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[:2] == [gym_env.ENV_ID, "1"]
