"""Scenarios as dm_control environments: the paper controller as a policy scores as the runner."""

import numpy as np
import pytest
from dm_control.rl import control
from same_run import assert_same_run

from blf_mujoco import envs, runner, scenario
from blf_mujoco.errors import ScenarioError


def _episode(env, policy):
    ts = env.reset()
    steps = 0
    while not ts.last():
        ts = env.step(policy(ts))
        steps += 1
    return ts, steps


def _runner(root, overrides, name="paper_one_link"):
    _, result = runner.run_scenario(scenario.load(root / "scenarios" / f"{name}.toml", overrides), None)
    return result


@pytest.mark.parametrize("overrides", [
    ["sim.t_end=2.5"],  # runs to the end: ok
    ["sim.t_end=5", "constraints.tau_d=2.0"],  # torque-starved: e2 reaches its barrier at t = 0.075 s
])
def test_paper_controller_as_policy_gives_the_runners_series_and_metrics(root, overrides):
    env = envs.build_environment(root / "scenarios" / "paper_one_link.toml", overrides)
    assert isinstance(env, control.Environment)
    ts, steps = _episode(env, envs.ControllerPolicy(env))
    r_env, r_run = env.task.result(), _runner(root, overrides)
    assert steps == len(r_run.series["t"]) and ts.discount == (1.0 if r_run.status == "ok" else 0.0)
    assert r_env.metrics["engine"] == "dm_control"
    assert_same_run(r_env, r_run)
    assert r_env.metrics["violations"].keys() == {"q", "qd"}
    assert r_env.metrics["barrier_violations"].keys() == {"e1", "e2", "e3"}


def test_injections_are_replayed_in_every_episode_as_in_the_runner(root):
    # Model error, a payload picked up on the way, white/step/impulse disturbances, sensor noise,
    # quantisation and a one-period actuation delay, all within 2.5 s.
    overrides = ["sim.t_end=2.5", "plant.payload.t_on=0.5",  # picked up; dropped (t = 20 s) after the end
                 'disturbances=[{kind="white", amplitude=0.2, bandwidth=20.0}, {kind="step", '
                 'amplitude=0.5, t_on=0.2}, {kind="impulse", amplitude=3.0, t_on=1.0, duration=0.05}]']
    env = envs.build_environment(root / "scenarios" / "paper_one_link_stress.toml", overrides)
    policy = envs.ControllerPolicy(env)
    ts = env.reset()
    assert not np.array_equal(ts.observation["q"], env.task.setup.q0)  # measured: noisy, quantised
    _episode(env, policy)
    r_run = _runner(root, overrides, "paper_one_link_stress")
    assert np.any(r_run.series["disturbance"]) and len(env.task.setup.payload.steps()) == 1
    assert_same_run(env.task.result(), r_run)
    _episode(env, policy)  # the payload's mass and the delay line start again as they were
    assert_same_run(env.task.result(), r_run)


def test_observations_actions_and_a_plain_agent(root):
    env = envs.build_environment(root / "scenarios" / "paper_one_link.toml", ["sim.t_end=0.3", "metrics.settle_time=0.1"])
    spec = env.action_spec()
    np.testing.assert_array_equal(spec.maximum, [10.0])
    np.testing.assert_array_equal(spec.minimum, [-10.0])
    ts = env.reset()
    obs_spec = env.observation_spec()
    assert list(ts.observation) == list(envs.OBSERVATIONS) == list(obs_spec)
    for key, value in ts.observation.items():
        obs_spec[key].validate(value)
    np.testing.assert_array_equal(ts.observation["q"], [0.2])
    np.testing.assert_allclose(ts.observation["yd"], [0.5])  # 0.5 cos(0.2 t) at t = 0
    # A dm_env agent that is not one of ours (constant torque): scored on q, q', tau and q - y_d.
    ts, steps = _episode(env, lambda ts: np.array([12.0]))  # beyond tau_d: commanded, clamped
    m = env.task.result().metrics
    assert steps == 300 and ts.last() and m["status"] == "violated"  # 10 N m against 4.9: q' leaves the box
    assert m["saturation_steps"] == [300] and m["max_abs_tau"] == [12.0]  # |tau_cmd| > tau_d all along
    assert m["violations"]["qd"][0] > 0 and m["failures"]["violation"]
    assert m["violations"].keys() == {"q", "qd"} and "max_abs_e2" not in m and "barrier_violations" not in m
    series = env.task.result().series
    np.testing.assert_array_equal(series["tau"], 10.0)  # what the motor applied
    np.testing.assert_allclose(m["max_abs_e1"], np.max(np.abs(series["q"] - series["yd"])))
    assert ts.reward == pytest.approx(-float((ts.observation["q"] - ts.observation["yd"]) @
                                             (ts.observation["q"] - ts.observation["yd"])))


def test_each_episode_gets_a_fresh_controller_and_the_viewer_runtime_drives_it(root):
    from dm_control.viewer import runtime

    overrides = ["sim.t_end=0.4", "metrics.settle_time=0.1"]
    env = envs.build_environment(root / "scenarios" / "paper_one_link.toml", overrides)
    policy = envs.ControllerPolicy(env)
    _episode(env, policy)
    first = env.task.result()
    _episode(env, policy)  # the LWNN starts again from its initial weights
    assert_same_run(env.task.result(), first)
    # dm_control.viewer.launch(env, policy=policy) steps the environment through this runtime;
    # run it headless, without a window.
    rt = runtime.Runtime(env, policy)
    for _ in range(100):
        rt.tick(0.05, False)
        if rt.state == runtime.State.STOPPED:
            break
    assert rt.state == runtime.State.STOPPED
    assert_same_run(env.task.result(), _runner(root, overrides))


def test_invalid_scenarios_raise_the_runners_errors(root):
    with pytest.raises(ScenarioError, match="initial"):
        envs.build_environment(root / "scenarios" / "paper_one_link.toml", ["initial.q=0.9"])
