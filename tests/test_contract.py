"""Contract tests over every scenario in scenarios/: it validates, builds, runs briefly, writes outputs."""

import json

import numpy as np
import pytest

from blf_mujoco import runner, scenario
from conftest import SCENARIOS

REQUIRED_METRICS = [
    "status", "t_end", "settle_time", "rms_e1", "rms_e1_settled", "max_abs_e1", "max_abs_q",
    "max_abs_qd", "max_abs_tau", "violations", "min_margin", "saturated_fraction", "steps",
    "wall_time_s",
]
CONSTRAINTS = ["q", "qd", "tau"]


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_runs_and_writes_its_outputs(tmp_path, path):
    scn = scenario.load(path, ["sim.t_end=0.6", "metrics.settle_time=0.3"])
    res, result = runner.run_scenario(scn, tmp_path)
    for name in ("metrics.json", "timeseries.npz", "scenario.toml"):
        assert (tmp_path / name).is_file()
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in REQUIRED_METRICS:
        assert key in m, key
    for c in CONSTRAINTS:
        assert len(m["violations"][c]) == res.n and len(m["min_margin"][c]) == res.n
    assert m["status"] in ("ok", "breached", "diverged")
    assert m["steps"] == res.steps
    ts = np.load(tmp_path / "timeseries.npz")
    for col in ("t", "q", "qd", "yd", "yd_dot", "yd_ddot", "tau_cmd", "tau", "f"):
        assert ts[col].shape[0] == m["steps"]
    # The resolved scenario reproduces the run exactly.
    again = scenario.load(tmp_path / "scenario.toml")
    _, r2 = runner.run_scenario(again, None)
    np.testing.assert_array_equal(r2.series["q"], result.series["q"])


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_scenario_documents_itself(path):
    scn = scenario.load(path)
    assert scn.cfg.scenario.description
    assert path.stem == scn.cfg.scenario.name
