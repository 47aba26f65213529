"""MuJoCo's stage timers are paused while the loop steps, and put back as they were after it."""

from __future__ import annotations

import threading

import mujoco
import numpy as np
import pytest

from blf_mujoco import runner, scenario, shipped, stage_timers
from blf_mujoco.loop import Loop

STEP = mujoco.mjtTimer.mjTIMER_STEP


def _stepped(model, data, steps=50) -> float:
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return data.timer[STEP].duration


@pytest.fixture
def one_link():
    model = mujoco.MjModel.from_xml_path(str(shipped.MODELS_DIR / "one_link.xml"))
    return model, mujoco.MjData(model)


def test_the_bindings_install_a_clock_that_paused_takes_off_and_puts_back(one_link):
    model, data = one_link
    before = stage_timers.installed()
    assert before, "the mujoco bindings no longer install a stage clock: stage_timers.py says they do"
    assert _stepped(model, data) > 0.0
    mujoco.mj_resetData(model, data)
    with stage_timers.paused():
        assert not stage_timers.installed()
        assert _stepped(model, data) == 0.0  # no clock read: nothing added up
    assert stage_timers.installed() == before
    assert _stepped(model, data) > 0.0


def test_nested_threaded_and_raising_pauses_restore_the_callback_once_the_last_ends():
    with pytest.raises(RuntimeError):
        with stage_timers.paused():
            with stage_timers.paused():
                assert not stage_timers.installed()
            assert not stage_timers.installed()  # the outer pause still holds
            raise RuntimeError("a loop that fails")
    assert stage_timers.installed()
    inside, go = threading.Event(), threading.Event()

    def other():
        with stage_timers.paused():
            inside.set()
            go.wait(5)

    t = threading.Thread(target=other)
    t.start()
    inside.wait(5)
    with stage_timers.paused():
        pass
    assert not stage_timers.installed()  # the other thread's loop is still running
    go.set()
    t.join(5)
    assert stage_timers.installed()


def test_a_run_is_the_same_with_the_timers_paused_and_leaves_them_installed(monkeypatch):
    scn = scenario.load("paper_one_link_corrected", ["sim.t_end=2"])
    seen = []
    step_to = Loop._run_to

    def spy(self, *args):
        seen.append(stage_timers.installed())
        return step_to(self, *args)

    monkeypatch.setattr(Loop, "_run_to", spy)
    paused = runner.simulate(runner.build(scenario.resolve(scn)))
    assert seen and not any(seen)  # every stretch of steps ran with the clock off
    assert stage_timers.installed()
    monkeypatch.setattr(stage_timers, "paused", _not_paused)
    timed = runner.simulate(runner.build(scenario.resolve(scn)))
    assert seen[-1] is True
    for key in paused.series:
        np.testing.assert_array_equal(paused.series[key], timed.series[key], err_msg=key)


class _not_paused:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
