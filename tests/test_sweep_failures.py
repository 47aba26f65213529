"""Sweeps that go wrong: signals, dead workers, bad arguments, concurrent sweeps, invalid points.

Each test reproduces one observed failure of ``blf-mujoco sweep`` on tiny sweeps of the shipped
one-link scenario. The signal tests run the CLI in a subprocess with points slow enough (the
Python loop over a long horizon) to be still running when the sweep process is signalled.
"""

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from blf_mujoco import batch, cli, sweep
from blf_mujoco.errors import ScenarioError

EXE = Path(sys.executable).with_name("blf-mujoco")
FAST = 'set = ["sim.t_end=0.2", "metrics.settle_time=0.1"]\nplots = false\n'
# About 15 s a point (the Python loop, 300 s of simulated time): still running when signalled.
SLOW = 'set = ["sim.t_end=300", "metrics.settle_time=0.1", \'sim.engine="python"\']\nplots = false\n'

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux process checks")


def _write(tmp_path, root, body, name="s.toml"):
    p = tmp_path / name
    base = root / "scenarios" / "paper_one_link.toml"
    p.write_text(f'[sweep]\nname = "t"\nbase = "{base}"\n' + body)
    return p


# ------------------------------------------------------------------------ process helpers
def _children(pid: int) -> list[int]:
    """Every descendant of pid (the pool's workers, the resource tracker)."""
    try:
        import psutil

        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except ImportError:
        pass
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(x) for x in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")  # a zombie has ended


def _wait_dead(pids: list[int], timeout: float) -> list[int]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        alive = [p for p in pids if _alive(p)]
        if not alive:
            return []
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def _kill_all(pids: list[int]) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass


def _start_slow_sweep(tmp_path, root):
    """A 2-worker sweep of 4 slow points, returned once both workers run a point."""
    path = _write(tmp_path, root, SLOW + '[sweep.grid]\n"controller.k1" = [0.4, 0.45, 0.5, 0.55]\n')
    out = tmp_path / "out"
    err = (tmp_path / "stderr.txt").open("w")
    proc = subprocess.Popen([str(EXE), "sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    end = time.monotonic() + 90
    while len(list(out.glob("runs/*/params.json"))) < 2:
        assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()
        assert time.monotonic() < end, "the workers did not start"
        time.sleep(0.1)
    kids = _children(proc.pid)
    assert len(kids) >= 2, kids
    return path, out, proc, kids


# ------------------------------------------------------------------------ 1. signals
def test_sigkill_of_the_sweep_ends_its_workers(tmp_path, root):
    _, out, proc, kids = _start_slow_sweep(tmp_path, root)
    try:
        proc.kill()
        proc.wait(timeout=10)
        assert _wait_dead(kids, 5) == []  # PR_SET_PDEATHSIG (or the parent-watch thread)
        assert not list(out.glob("runs/*/metrics.json"))
    finally:
        proc.kill()
        _kill_all(kids)


def test_the_parent_watch_thread_alone_ends_an_orphaned_worker():
    # The portable fallback of PR_SET_PDEATHSIG: a child running only batch._watch_parent.
    child = ("import os, sys, threading, time; from blf_mujoco import batch; "
             "threading.Thread(target=batch._watch_parent, args=(os.getppid(), 0.1), daemon=True).start(); "
             "print(os.getpid(), flush=True); time.sleep(60)")
    parent = ("import subprocess, sys, time; "
              f"subprocess.Popen([sys.executable, '-c', {child!r}]); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    pid = None
    try:
        pid = int(proc.stdout.readline())
        proc.kill()
        proc.wait(timeout=10)
        assert _wait_dead([pid], 5) == []
    finally:
        proc.kill()
        proc.stdout.close()
        _kill_all([pid] if pid else [])


def test_sigterm_stops_the_sweep_like_ctrl_c_and_a_second_sweep_meets_the_lock(tmp_path, root):
    path, out, proc, kids = _start_slow_sweep(tmp_path, root)
    try:
        # 5. A second sweep into the same folder while the first runs: refused, one line, exit 2.
        second = subprocess.Popen([str(EXE), "sweep", str(path), "--out", str(out), "--quiet"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                  start_new_session=True)
        try:
            _, second_err = second.communicate(timeout=30)
        except subprocess.TimeoutExpired:  # it runs the points too: end it and its workers
            _kill_all(_children(second.pid) + [second.pid])
            second.wait()
            pytest.fail("a second sweep into the same folder was not refused")
        assert second.returncode == 2, second_err
        assert len(second_err.strip().splitlines()) == 1 and ".lock" in second_err
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=20)
        err = (tmp_path / "stderr.txt").read_text().strip().splitlines()
        assert rc in (130, 143), (rc, err)
        assert len(err) == 1, err
        assert _wait_dead(kids, 5) == []
        assert not (out / "results.csv").exists()  # interrupted: no table of a partial sweep
    finally:
        proc.kill()
        _kill_all(kids)


# ------------------------------------------------------------------------ 2. a worker dies
def test_a_killed_worker_is_a_failed_point_and_the_sweep_goes_on(tmp_path, root, monkeypatch):
    path = _write(tmp_path, root, FAST + '[sweep.grid]\n"controller.k1" = [0.35, 0.4, 0.5]\n')
    out = tmp_path / "out"
    monkeypatch.setenv(sweep.TEST_KILL_ENV, "controller.k1=0.4")
    s = sweep.run_sweep(path, out, workers=2, progress=False)
    assert s["runs"] == 3 and s["errors"] == 1 and s["valid"] == 2 and s["resumed"] == 0
    assert json.loads((out / "summary.json").read_text())["errors"] == 1
    rows = (out / "results.csv").read_text().splitlines()[1:]  # the header has a column "failed"
    failed = [r for r in rows if ",failed," in r]
    assert len(failed) == 1 and ",0.4," in failed[0] and "SIGKILL" in failed[0]
    errors = [json.loads(p.read_text()) for p in out.glob("runs/*/error.json")]
    assert len(errors) == 1 and errors[0]["status"] == "failed" and "SIGKILL" in errors[0]["error"]
    assert len(list(out.glob("runs/*/metrics.json"))) == 2
    # A restart reruns the failed point (not the finished ones).
    monkeypatch.delenv(sweep.TEST_KILL_ENV)
    s2 = sweep.run_sweep(path, out, workers=1, progress=False)
    assert s2["errors"] == 0 and s2["valid"] == 3 and s2["resumed"] == 2
    assert not list(out.glob("runs/*/error.json"))


class _DyingWorker:
    """A pool worker as _death_reason sees it right after the pool broke: its exit code is not known
    yet (the pool's thread is reaping it) for the first ``unknown`` reads."""

    def __init__(self, code: int, unknown: int):
        self.code, self.unknown, self.joins = code, unknown, 0

    def join(self, timeout=None):
        self.joins += 1

    @property
    def exitcode(self):
        if self.unknown > 0:
            self.unknown -= 1
            return None
        return self.code


def test_the_death_reason_waits_for_the_exit_code_of_a_worker_being_reaped():
    # The race behind "its worker process died while running it" without SIGKILL (issue 16, item 18).
    w = _DyingWorker(-signal.SIGKILL, unknown=5)
    assert batch._death_reason([w]) == "its worker process was killed by SIGKILL (out of memory?) while running it"
    assert w.joins == 1
    assert batch._death_reason([_DyingWorker(3, unknown=2)]) == "its worker process exited with code 3 while running it"


# ------------------------------------------------------------------------ 3. bad arguments
@pytest.mark.parametrize("args", [["--workers", "-1"], ["--workers", "0"],
                                  ["--executor", "dask", "--address", "tcp://127.0.0.1:1"]])
def test_bad_workers_or_unreachable_dask_are_one_line_and_leave_nothing(tmp_path, root, capfd, args):
    if "dask" in args:
        pytest.importorskip("distributed")
    path = _write(tmp_path, root, FAST + '[sweep.grid]\n"controller.k1" = [0.5]\n')
    out = tmp_path / "out"
    t0 = time.monotonic()
    rc = cli.main(["sweep", str(path), "--out", str(out), "--quiet", *args])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("error: --workers" if "--workers" in args else "error: --address")
    assert time.monotonic() - t0 < 20
    assert not out.exists()


# ------------------------------------------------------------------------ 4. resumed
def test_a_fresh_sweep_resumes_nothing(tmp_path, root):
    # 0.2 runs; -0.4 is invalid at build time (e1(0) outside k1: error.json); 1.5 is outside the box
    path = _write(tmp_path, root, FAST + '[sweep.grid]\n"initial.q" = [0.2, -0.4, 1.5]\n')
    s = sweep.run_sweep(path, tmp_path / "o", workers=1, progress=False)
    assert s["invalid"] == 1 and s["outside_domain"] == 1 and s["valid"] == 1 and s["resumed"] == 0
    s2 = sweep.run_sweep(path, tmp_path / "o", workers=1, progress=False)
    assert s2["invalid"] == 1 and s2["outside_domain"] == 1 and s2["valid"] == 1
    assert s2["resumed"] == 2  # metrics.json + error.json (outside_domain); the invalid one is decided here


# ------------------------------------------------------------------------ 5. the folder's lock
def test_a_locked_folder_is_refused_and_the_lock_is_released(tmp_path, root):
    path = _write(tmp_path, root, FAST + '[sweep.grid]\n"controller.k1" = [0.5]\n')
    out = tmp_path / "out"
    out.mkdir()
    with (out / ".lock").open("a+") as held:  # another sweep, as far as flock is concerned
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ScenarioError, match=r"\.lock.*another sweep"):
            sweep.run_sweep(path, out, workers=1, progress=False)
        assert not (out / "runs").exists()
    # The lock file of a sweep that has ended (or crashed) does not block the next one ...
    assert sweep.run_sweep(path, out, workers=1, progress=False)["valid"] == 1
    # ... and a finished sweep has released its lock.
    with (out / ".lock").open("a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


# ------------------------------------------------------------------------ 6. invalid points
@pytest.mark.parametrize("values", ["[-1.0, 0.5]", "[0.5, -1.0]"])
def test_an_invalid_point_is_a_row_whatever_its_place(tmp_path, root, capfd, values):
    path = _write(tmp_path, root, FAST + f'[sweep.grid]\n"controller.k1" = {values}\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--quiet"]) == 0, capfd.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["invalid"] == 1 and s["valid"] == 1 and s["resumed"] == 0
    text = (out / "results.csv").read_text()
    assert ",-1.0,invalid,controller.k1: " in text


def test_only_errors_of_the_sweep_itself_exit_2(tmp_path, root):
    # A typo'd key, wherever it is among the points' errors.
    for grid in ('"controller.k1" = [-1.0, 0.5]\n"controller.k11" = [1.0]\n',
                 '"controller.k11" = [1.0]\n"controller.k1" = [0.5, -1.0]\n'):
        with pytest.raises(ScenarioError, match=r"sweep\.grid\.controller\.k11"):
            sweep.run_sweep(_write(tmp_path, root, FAST + "[sweep.grid]\n" + grid), tmp_path / "x",
                            workers=1, progress=False)
    # A base that is invalid on its own, which no point makes valid.
    body = FAST.replace('"sim.t_end=0.2"', '"sim.t_end=0.2", "controller.k1=-1.0"')
    with pytest.raises(ScenarioError, match="controller.k1"):
        sweep.run_sweep(_write(tmp_path, root, body + '[sweep.grid]\n"controller.k2" = [0.6, 0.7]\n'),
                        tmp_path / "x", workers=1, progress=False)
    assert not (tmp_path / "x").exists()
    # The same base, made valid by a point: the other point is an invalid row.
    s = sweep.run_sweep(_write(tmp_path, root, body + '[sweep.grid]\n"controller.k1" = [-1.0, 0.5]\n'),
                        tmp_path / "y", workers=1, progress=False)
    assert s["invalid"] == 1 and s["valid"] == 1
