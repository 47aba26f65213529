"""Contract tests over every scenario in scenarios/: it validates, builds, runs briefly, writes outputs.

Each shipped scenario runs for SHORT (0.6 s, settled from 0.3 s) into a fresh folder. What a user
relies on: the status that short run ends with (``SHORT_STATUS``, found by running them; a new
scenario must add its own), an ``ok`` run inside every constraint, a run folder with exactly the
documented files, ``steps`` rows in the time series, and a resolved ``scenario.toml`` that reruns
to the same metrics and series.
"""

import json

import numpy as np
import pytest
from conftest import SCENARIOS

from blf_mujoco import metrics, presets, runner, scenario

SHORT = ["sim.t_end=0.6", "metrics.settle_time=0.3"]

#: The status of each shipped scenario's SHORT run. All of them hold their constraints over the
#: first 0.6 s; a scenario that stops doing so (or a status computed wrongly) fails here.
SHORT_STATUS = {
    "panda_circle": "ok",
    "panda_model_error": "ok",
    "panda_multisine": "ok",
    "panda_pick_place": "ok",
    "panda_sine": "ok",
    "paper_one_link": "ok",
    "paper_one_link_corrected": "ok",
    "paper_one_link_stress": "ok",
    "serial_arm4_sine": "ok",
    "two_link_sine": "ok",
    "two_link_table": "ok",
    "ur5_sine": "ok",
    "xarm7_sine": "ok",
}

REQUIRED_METRICS = [
    "status", "t_end", "settle_time", "rms_e1", "rms_e1_settled", "max_abs_e1", "max_abs_q",
    "max_abs_qd", "max_abs_tau", "violations", "min_margin", "saturated_fraction", "steps",
    "wall_time_s", "failed", "failures", "saturation_steps", "saturation_max_excess", "breakdown_time",
    "violation_seconds", "violation_max_excess", "violation_first_time", "q0", "qd0",
]
#: The box on the realised state (a failure when left) and the commanded torque (its margin).
CONSTRAINTS = ["q", "qd"]
#: What a run folder holds (docs/outputs.md): nothing else, nothing less.
RUN_FILES = {".blf-mujoco.json", "metrics.json", "scenario.toml", "timeseries.npz",
             "fig1a_errors.png", "fig1b_states.png", "fig1c_f_tilde.png"}
#: Metrics that measure the machine, not the run: they differ between two identical runs.
TIMING = {"wall_time_s", "realtime_factor", "nn_time_share"}


def test_every_shipped_scenario_has_an_expected_short_status():
    assert sorted(SHORT_STATUS) == [p.stem for p in SCENARIOS]
    assert sorted(SHORT_STATUS) == [s for s in scenario.shipped_scenarios() if not s.startswith("sweeps/")]


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_runs_and_writes_its_outputs(tmp_path, path):
    out = tmp_path / "run"
    scn = scenario.load(path, SHORT)
    res, result = runner.run_scenario(scn, out)

    # The folder, whole: exactly the documented files, and no staging folder left beside it.
    assert {p.name for p in out.iterdir()} == RUN_FILES
    assert [p.name for p in tmp_path.iterdir()] == ["run"]

    m = json.loads((out / "metrics.json").read_text())
    for key in REQUIRED_METRICS:
        assert key in m, key
    for c in CONSTRAINTS:
        assert len(m["violations"][c]) == res.n and len(m["min_margin"][c]) == res.n
    assert set(m["violations"]) == {"q", "qd"} and len(m["min_margin"]["tau"]) == res.n
    assert len(m["saturation_steps"]) == res.n and len(m["q0"]) == len(m["qd0"]) == res.n

    # The status this short run is known to end with.
    assert m["status"] == SHORT_STATUS[path.stem], m["stop_reason"]
    assert result.status == m["status"]
    if m["status"] == "ok":
        assert m["stop_reason"] is None
        for c in CONSTRAINTS:
            assert m["violations"][c] == [0] * res.n, c
            assert min(m["min_margin"][c]) > 0, c
        assert not m["failed"] and not any(m["failures"].values()) and m["breakdown_time"] is None
        assert m["steps"] == m["steps_planned"] == res.steps  # the whole horizon ran
        assert m["t_end"] == pytest.approx(0.6, abs=res.control_dt)
        assert m["mujoco_warnings"] == {}

    # steps is the number of rows of every column of timeseries.npz.
    ts = np.load(out / "timeseries.npz")
    assert ts["t"].shape == (m["steps"],)
    for col in ("q", "qd", "yd", "yd_dot", "yd_ddot", "tau_cmd", "tau", "f"):
        assert ts[col].shape == (m["steps"], res.n), col
    np.testing.assert_allclose(ts["t"][-1] + res.control_dt, m["t_end"], atol=1e-9)

    # The resolved scenario.toml reloads to the same scenario and reruns to the same metrics and series.
    again = scenario.load(out / "scenario.toml")
    res2, r2 = runner.run_scenario(again, None)
    assert res2.to_dict() == res.to_dict()
    m2 = json.loads(json.dumps(metrics.jsonable(r2.metrics)))
    assert {k: v for k, v in m2.items() if k not in TIMING} == {k: v for k, v in m.items() if k not in TIMING}
    for col in ts.files:
        if col != "joint_names":
            np.testing.assert_array_equal(r2.series[col], ts[col], err_msg=col)


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_scenario_documents_itself(path):
    scn = scenario.load(path)
    assert scn.cfg.scenario.description
    assert path.stem == scn.cfg.scenario.name


#: The update-law ablation presets (docs/compare.md), each run SHORT on a shipped arm.
UPDATE_PRESETS = ["blf_sigma", "blf_emod", "blf_composite_learning"]


@pytest.mark.parametrize("name", ["two_link_sine", "panda_sine"])
def test_update_law_presets_run_and_hold_their_constraints(name):
    from blf_mujoco import compare

    for e in compare.entries(scenario.load(name, SHORT), UPDATE_PRESETS):
        m = runner.run_scenario(e.scn, None)[1].metrics
        assert m["status"] == "ok", (name, e.name, m["status"])
        assert m["engine"] == ("python" if e.name == "blf_composite_learning" else "compiled")
        assert m["steps"] > 0 and np.isfinite(m["rms_e1"]).all()

# ------------------------------------------------------------------ the barrier-ablation presets
@pytest.mark.parametrize("preset", sorted(presets.BARRIER_ABLATIONS))
@pytest.mark.parametrize("arm", ["paper_one_link", "two_link_sine"])
def test_barrier_ablation_presets_meet_the_contract(tmp_path, preset, arm):
    """Each barrier ablation (docs/compare.md#barrier-ablations) is blf_lwnn with its layers quadratic: it runs the
    short horizon inside the box, names only the barriers it keeps, and its resolved scenario.toml
    reruns to the same metrics."""
    base = scenario.load(arm, SHORT)
    table, _ = presets.controller_table(preset, base, scenario.resolve(base), {}, "compare")
    ref, _ = presets.controller_table("blf_lwnn", base, scenario.resolve(base), {}, "compare")
    layers = presets.BARRIER_ABLATIONS[preset][0]
    assert table["barrier"] == {k: ("quadratic" if k in layers else "log") for k in ("e1", "e2", "e3")}
    assert {k: v for k, v in table.items() if k != "barrier"} == {k: v for k, v in ref.items() if k != "barrier"}
    d = base.to_dict()
    d["controller"] = table
    scn = scenario.from_dict(d, f"{arm} [{preset}]")
    out = tmp_path / "run"
    res, result = runner.run_scenario(scn, out)
    assert {p.name for p in out.iterdir()} == RUN_FILES
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["steps"] == res.steps, m["stop_reason"]
    assert set(m.get("barrier_violations", {})) == {"e1", "e2", "e3"} - set(layers)  # none: no key
    again = scenario.load(out / "scenario.toml")
    assert again.controller.barrier.model_dump() == table["barrier"]
    m2 = json.loads(json.dumps(metrics.jsonable(runner.run_scenario(again, None)[1].metrics)))
    assert {k: v for k, v in m2.items() if k not in TIMING} == {k: v for k, v in m.items() if k not in TIMING}
