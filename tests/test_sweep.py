"""Sweeps: points, hashing, resume, invalid points, summary, and the Dask executor."""

import json

import numpy as np
import pytest

from blf_mujoco import batch, sweep
from blf_mujoco.errors import ScenarioError


def _write(tmp_path, root, body, name="s.toml"):
    p = tmp_path / name
    p.write_text(f'[sweep]\nname = "t"\nbase = "{root / "scenarios" / "paper_one_link.toml"}"\n' + body)
    return p


GRID = 'set = ["sim.t_end=2.5"]\n[sweep.grid]\n"controller.k1" = [0.35, 0.5]\n"constraints.tau_d" = [2.0, 10.0]\n'


def test_grid_points_and_random_points_are_seeded(tmp_path, root):
    cfg, _ = sweep.load(_write(tmp_path, root, GRID))
    pts = sweep.points(cfg)
    assert len(pts) == 4 and {p["controller.k1"] for p in pts} == {0.35, 0.5}
    body = ('mode = "random"\nsamples = 5\nseed = 3\n[sweep.random]\n'
            '"controller.lambda2" = {uniform = [2.0, 8.0]}\n"scenario.seed" = {integers = [0, 10]}\n'
            '"initial.random" = {choice = ["box", "feasible"]}\n')
    cfg, _ = sweep.load(_write(tmp_path, root, body))
    a, b = sweep.points(cfg), sweep.points(cfg)
    assert a == b and len(a) == 5
    assert all(2.0 <= p["controller.lambda2"] <= 8.0 and 0 <= p["scenario.seed"] < 10 for p in a)


def test_sweep_runs_resumes_and_summarises(tmp_path, root):
    path = _write(tmp_path, root, GRID)
    out = tmp_path / "out"
    s = sweep.run_sweep(path, out, workers=2, progress=False)
    assert s["runs"] == 4 and s["valid"] == 4 and s["resumed"] == 0
    assert s["failed"] == 2 and s["failure_rate"] == 0.5  # tau_d = 2 cannot hold the link: the law breaks down
    assert s["breakdown"] == 2 and s["failure_low"] < 0.5 < s["failure_high"]
    assert s["rms_e1_cvar50"] >= s["rms_e1_mean"]
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 4 and all((r / "metrics.json").is_file() for r in runs)
    rows = (out / "results.csv").read_text().splitlines()
    assert rows[0].startswith("run,controller.k1,constraints.tau_d,status") and len(rows) == 5
    # An interrupted sweep: one run lost its metrics; a restart reruns that one only.
    (runs[0] / "metrics.json").unlink()
    before = {r.name: (r / "metrics.json").stat().st_mtime_ns for r in runs[1:]}
    s2 = sweep.run_sweep(path, out, workers=1, progress=False)
    assert s2["resumed"] == 3 and s2["runs"] == 4 and (runs[0] / "metrics.json").is_file()
    assert {r.name: (r / "metrics.json").stat().st_mtime_ns for r in runs[1:]} == before
    assert s2["failure_rate"] == s["failure_rate"]


def test_invalid_points_are_recorded_not_failures(tmp_path, root):
    body = 'set = ["sim.t_end=2.5"]\n[sweep.grid]\n"initial.q" = [0.2, -0.4, 1.5]\n'
    s = sweep.run_sweep(_write(tmp_path, root, body), tmp_path / "o", workers=1, progress=False)
    # -0.4: e1(0) = -0.9 is outside k1 (build: the law is undefined there); 1.5: outside the box (resolve)
    assert s["invalid"] == 1 and s["outside_domain"] == 1 and s["valid"] == 1 and s["failed"] == 0
    text = (tmp_path / "o" / "results.csv").read_text()
    assert "outside the constraint box" in text and "barrier" in text and ",outside_domain," in text


def test_sweep_file_errors_name_the_key(tmp_path, root):
    with pytest.raises(ScenarioError, match="sweep.grdi"):
        sweep.load(_write(tmp_path, root, '[sweep.grdi]\n"controller.k1" = [1.0]\n'))
    with pytest.raises(ScenarioError, match="sweep.grid"):
        sweep.load(_write(tmp_path, root, 'mode = "grid"\n'))
    with pytest.raises(ScenarioError, match="exactly one"):
        sweep.load(_write(tmp_path, root, 'mode = "random"\n[sweep.random]\n"a" = {uniform = [0, 1], choice = [1]}\n'))
    with pytest.raises(ScenarioError, match="controller.k11"):
        sweep.run_sweep(_write(tmp_path, root, '[sweep.grid]\n"controller.k11" = [1.0]\n'), tmp_path / "x",
                        workers=1, progress=False)


def test_the_same_sweep_on_a_dask_local_cluster(tmp_path, root):
    distributed = pytest.importorskip("distributed")
    path = _write(tmp_path, root, GRID)
    local = sweep.run_sweep(path, tmp_path / "local", workers=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = sweep.run_sweep(path, tmp_path / "dask", executor="dask", address=cluster.scheduler_address,
                                 progress=False)
    for key in ("runs", "failed", "failure_rate", "rms_e1_mean", "rms_e1_cvar50"):
        assert remote[key] == local[key], key
    a = {p.name: json.loads((p / "metrics.json").read_text())["rms_e1"] for p in (tmp_path / "local" / "runs").iterdir()}
    b = {p.name: json.loads((p / "metrics.json").read_text())["rms_e1"] for p in (tmp_path / "dask" / "runs").iterdir()}
    assert a == b  # same hashes, same numbers
    assert np.isfinite(list(a.values())).all()


def test_dask_executor_needs_an_address():
    with pytest.raises(ScenarioError, match="address"):
        batch.Executor("dask", None, None)


def test_repeated_points_run_once(tmp_path, root):
    body = 'set = ["sim.t_end=2.5"]\n[sweep.grid]\n"controller.k1" = [0.4, 0.5, 0.5]\n'
    s = sweep.run_sweep(_write(tmp_path, root, body), tmp_path / "o", workers=1, progress=False)
    assert s["points"] == 3 and s["distinct"] == 2 and s["runs"] == 2
    assert len(list((tmp_path / "o" / "runs").iterdir())) == 2
    params = json.loads(next((tmp_path / "o" / "runs").iterdir()).joinpath("params.json").read_text())
    assert set(params) == {"label", "fingerprint", "blf_mujoco"}
