"""Nothing of the user's is lost (issue 16, data loss): every output folder and file of every command
is new, empty, or this tool's own; files are written whole; a full disk is one line and keeps the
previous outputs; a resumed batch reuses only what was computed from the same inputs and code."""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from blf_mujoco import batch, cli, outputs, scenario

SHORT = ["--set", "sim.t_end=0.2", "--set", "metrics.settle_time=0.1", "--set", "output.plots=false"]
PAPER = scenario.locate("paper_one_link")


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def _user_folder(p: Path) -> dict[str, bytes]:
    """The issue's example: a metrics.json beside a user's thesis and checkpoints."""
    (p / "checkpoints").mkdir(parents=True)
    (p / "metrics.json").write_text("x")
    (p / "checkpoints" / "model.pt").write_text("w")
    (p / "thesis.tex").write_text("d")
    return _tree(p)


# ------------------------------------------------------------------ 1. run and compare folders
@pytest.mark.parametrize("command", ["run", "compare"])
def test_a_folder_with_a_metrics_json_and_user_files_is_refused(tmp_path, capsys, command):
    out = tmp_path / "p"
    before = _user_folder(out)
    extra = ["--controllers", "pd"] if command == "compare" else []
    assert cli.main([command, "paper_one_link", *SHORT, *extra, "--quiet", "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "--out" in line and "is not a folder this tool wrote" in line
    assert _tree(out) == before


@pytest.mark.parametrize("intruder", ["note.txt", ".hidden", "sub/deep.txt", "emptydir/"])
def test_a_users_entry_inside_a_real_run_folder_is_never_removed(tmp_path, capsys, intruder):
    out = tmp_path / "run"
    assert cli.main(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(out)]) == 0
    target = out / intruder.rstrip("/")
    if intruder.endswith("/"):
        target.mkdir()
    else:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("mine")
    before = _tree(out)
    assert cli.main(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(out)]) == 2
    assert f"holds '{intruder.rstrip('/').split('/')[0]}" in _one_line(capsys)
    assert _tree(out) == before and target.exists()


def test_a_run_folder_of_this_tool_is_replaced_whole(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(out)]) == 0
    m = outputs.read_manifest(out)
    assert m["kind"] == "run" and set(m["files"]) == {"metrics.json", "scenario.toml", "timeseries.npz"}
    assert cli.main(["run", "paper_one_link", *SHORT, "--set", "sim.t_end=0.3", "--quiet", "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["steps"] == 300


def test_a_compare_folder_is_not_a_run_folder(tmp_path, capsys):
    out = tmp_path / "x"
    assert cli.main(["compare", "paper_one_link", *SHORT, "--controllers", "pd", "--quiet", "--out", str(out)]) == 0
    assert cli.main(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(out)]) == 2
    assert "holds the outputs of a 'compare'" in _one_line(capsys)


# ------------------------------------------------------------------ 2. sweep and benchmark folders
def _sweep_file(tmp_path: Path, name: str = "t") -> Path:
    p = tmp_path / "s.toml"
    p.write_text(f'[sweep]\nname = "{name}"\nbase = "{PAPER}"\nset = ["sim.t_end=0.2", "metrics.settle_time=0.1"]\n'
                 'plots = false\n[sweep.grid]\n"controller.k1" = [0.4, 0.5]\n')
    return p


def _bench_file(tmp_path: Path) -> Path:
    p = tmp_path / "b.toml"
    p.write_text('[benchmark]\nname = "b"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\n'
                 'set = ["sim.t_end=0.2", "metrics.settle_time=0.1"]\n[benchmark.conditions.nominal]\nset = []\n')
    return p


@pytest.mark.parametrize("command", ["sweep", "benchmark"])
@pytest.mark.parametrize("where", ["cwd", "home", "user-results"])
def test_sweep_and_benchmark_never_write_into_a_users_folder(tmp_path, capsys, monkeypatch, command, where):
    spec = _sweep_file(tmp_path) if command == "sweep" else _bench_file(tmp_path)
    user = tmp_path / "user"
    user.mkdir()
    (user / "results.csv").write_text("mine\n")
    (user / "summary.md").write_text("mine\n")
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(user)
    out = {"cwd": ".", "home": str(home), "user-results": str(user)}[where]
    before = _tree(user), _tree(home)
    assert cli.main([command, str(spec), "--out", out, "--workers", "1", "--quiet"]) == 2
    assert "--out" in _one_line(capsys)
    assert (_tree(user), _tree(home)) == before


@pytest.mark.parametrize("command", ["sweep", "benchmark"])
def test_a_batch_folder_is_resumed_only_by_its_own_batch(tmp_path, capsys, command):
    spec = _sweep_file(tmp_path) if command == "sweep" else _bench_file(tmp_path)
    out = tmp_path / "out"
    assert cli.main([command, str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    m = outputs.read_manifest(out)
    assert m["kind"] == command
    (out / "notes.txt").write_text("mine")  # a user's note in the batch's folder is kept, never touched
    assert cli.main([command, str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    other = _sweep_file(tmp_path, "other") if command == "sweep" else None
    if other is not None:
        assert cli.main(["sweep", str(other), "--out", str(out), "--workers", "1", "--quiet"]) == 2
        assert "holds the outputs of the sweep 't'" in _one_line(capsys)


def test_a_directory_named_lock_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    assert cli.main(["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    (out / ".lock").unlink()
    (out / ".lock").mkdir()
    assert cli.main(["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    assert ".lock" in _one_line(capsys)


# ------------------------------------------------------------------ 3. single files
def test_check_json_never_overwrites_its_input_or_a_users_file(tmp_path, capsys):
    scn = tmp_path / "s.toml"
    shutil.copy(PAPER, scn)
    text = scn.read_bytes()
    assert cli.main(["check", str(scn), "--json", str(scn)]) == 2
    assert "input of this command" in _one_line(capsys) and scn.read_bytes() == text
    mine = tmp_path / "mine.json"
    mine.write_text('{"my": "data"}')
    assert cli.main(["check", str(scn), "--json", str(mine)]) == 2
    assert "not an output of blf-mujoco check" in _one_line(capsys) and mine.read_text() == '{"my": "data"}'
    report = tmp_path / "report.json"
    assert cli.main(["check", str(scn), "--json", str(report)]) == 0
    assert json.loads(report.read_text())["generator"] == "blf-mujoco check"
    capsys.readouterr()
    assert cli.main(["check", str(scn), "--json", str(report)]) == 0  # its own report: rewritten
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_benchmark_docs_never_overwrites_a_users_page(tmp_path, capsys):
    page = tmp_path / "page.md"
    page.write_text("# my notes\n")
    assert cli.main(["benchmark", str(_bench_file(tmp_path)), "--out", str(tmp_path / "o"), "--docs", str(page),
                     "--workers", "1", "--quiet"]) == 2
    assert "--docs" in _one_line(capsys) and page.read_text() == "# my notes\n"
    assert not (tmp_path / "o").exists()
    page.unlink()
    assert cli.main(["benchmark", str(_bench_file(tmp_path)), "--out", str(tmp_path / "o"), "--docs", str(page),
                     "--workers", "1", "--quiet"]) == 0
    assert cli.main(["benchmark", str(_bench_file(tmp_path)), "--out", str(tmp_path / "o"), "--docs", str(page),
                     "--workers", "1", "--quiet"]) == 0  # its own page: rewritten


def test_reproduce_never_overwrites_a_users_page(tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "models.md").write_text("mine\n")
    assert cli.main(["reproduce", "--docs", str(docs), "--pages", "models"]) == 2
    assert "models.md" in _one_line(capsys) and (docs / "models.md").read_text() == "mine\n"


def test_a_video_outside_the_run_never_overwrites_a_users_file(tmp_path, capsys):
    mine = tmp_path / "holiday.mp4"
    mine.write_bytes(b"not a video of this tool")
    assert cli.main(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(tmp_path / "r"),
                     "--video", str(mine), "--size", "320x240"]) == 2
    assert "--video" in _one_line(capsys) and mine.read_bytes() == b"not a video of this tool"
    assert not (tmp_path / "r").exists()


def test_write_atomic_leaves_the_old_file_or_the_new_one(tmp_path, monkeypatch):
    p = tmp_path / "f.json"
    outputs.write_atomic(p, "old")

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(outputs.OutputError, match="disk is full"):
        outputs.write_atomic(p, "new")
    assert p.read_text() == "old" and [x.name for x in tmp_path.iterdir()] == ["f.json"]


# ------------------------------------------------------------------ 4. a full disk
def _limited(limit: int):
    """preexec_fn: files larger than ``limit`` bytes cannot be written (EFBIG, as on a full disk)."""
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def _cli(args: list[str], cwd: Path, limit: int | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "blf_mujoco", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300, preexec_fn=_limited(limit) if limit else None)


def _no_partial(folder: Path) -> None:
    assert not [p for p in folder.rglob("*") if ".tmp-" in p.name or p.name.endswith(".partial")], \
        [str(p) for p in folder.rglob("*")]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE")
def test_a_full_disk_during_a_run_is_one_line_and_keeps_the_previous_run(tmp_path):
    out = tmp_path / "run"
    ok = _cli(["run", "paper_one_link", *SHORT, "--quiet", "--out", str(out)], tmp_path)
    assert ok.returncode == 0, ok.stderr
    before = _tree(out)
    full = _cli(["run", "paper_one_link", "--set", "sim.t_end=20", "--set", "output.plots=false", "--quiet",
                 "--out", str(out)], tmp_path, limit=200_000)
    lines = full.stderr.strip().splitlines()
    assert full.returncode == 2 and len(lines) == 1 and "disk is full" in lines[0] and str(out) in lines[0], full.stderr
    assert "Traceback" not in full.stderr
    assert _tree(out) == before
    _no_partial(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE")
def test_a_full_disk_during_a_sweep_is_one_line_and_no_partial_file_is_kept(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(f'[sweep]\nname = "t"\nbase = "{PAPER}"\nset = ["sim.t_end=2", "metrics.settle_time=0.1"]\n'
                    'plots = false\nkeep_timeseries = true\n[sweep.grid]\n"controller.k1" = [0.4, 0.45, 0.5]\n')
    out = tmp_path / "out"
    full = _cli(["sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet"], tmp_path, limit=20_000)
    lines = full.stderr.strip().splitlines()
    assert full.returncode == 2 and len(lines) == 1 and "disk is full" in lines[0], full.stderr
    _no_partial(out)
    assert not list(out.glob("runs/*/timeseries.npz")) and not (out / "summary.json").exists()
    for m in out.glob("runs/*/metrics.json"):  # whatever was written is whole
        json.loads(m.read_text())
    ok = _cli(["sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet"], tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert json.loads((out / "summary.json").read_text())["valid"] == 3


@pytest.mark.skipif(os.geteuid() != 0 or not sys.platform.startswith("linux"), reason="mounts a small tmpfs (root)")
def test_enospc_on_a_real_full_file_system(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        r = _cli(["run", "paper_one_link", "--set", "sim.t_end=20", "--set", "output.plots=false", "--quiet",
                  "--out", str(mnt / "run")], tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "No space left on device" in lines[0], r.stderr
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


# ------------------------------------------------------------------ 7. sizes and laziness
def test_a_huge_grid_is_refused_at_once_unless_asked(tmp_path, capsys):
    spec = tmp_path / "big.toml"
    values = "[" + ", ".join(str(0.3 + i * 1e-3) for i in range(100)) + "]"
    spec.write_text(f'[sweep]\nname = "big"\nbase = "{PAPER}"\n[sweep.grid]\n"controller.k1" = {values}\n'
                    f'"controller.k2" = {values}\n"controller.lambda2" = {values}\n')
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    line = _one_line(capsys)
    assert "1,000,000 points" in line and "--yes" in line and "sweep.grid" in line
    assert not (tmp_path / "o").exists()


def test_huge_samples_and_seeds_are_refused(tmp_path, capsys):
    spec = tmp_path / "r.toml"
    spec.write_text(f'[sweep]\nname = "r"\nbase = "{PAPER}"\nmode = "random"\nsamples = 100000000\n'
                    '[sweep.random]\n"controller.k1" = {uniform = [0.3, 0.5]}\n')
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "sweep.samples" in _one_line(capsys)
    suite = tmp_path / "b.toml"
    suite.write_text('[benchmark]\nname = "b"\narms = ["paper_one_link"]\ncontrollers = ["pd"]\nseeds = 1000000000\n'
                     '[benchmark.conditions.random]\nset = [\'initial.random="box"\']\n')  # random: every seed runs
    assert cli.main(["benchmark", str(suite), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "benchmark.seeds" in _one_line(capsys)
    assert not (tmp_path / "o").exists()


def test_more_workers_than_cores_is_refused(tmp_path, capsys):
    n = (os.cpu_count() or 1) + 1
    assert cli.main(["sweep", str(_sweep_file(tmp_path)), "--out", str(tmp_path / "o"), "--workers", str(n),
                     "--quiet"]) == 2
    assert "--workers" in _one_line(capsys) and not (tmp_path / "o").exists()


def test_points_are_generated_lazily(tmp_path):
    from blf_mujoco import sweep

    spec = tmp_path / "r.toml"
    spec.write_text(f'[sweep]\nname = "r"\nbase = "{PAPER}"\nmode = "random"\nsamples = 100000000\n'
                    '[sweep.random]\n"controller.k1" = {uniform = [0.3, 0.5]}\n')
    cfg, _ = sweep.load(spec)
    it = sweep.iter_points(cfg)
    first = [next(it) for _ in range(3)]
    assert len(first) == 3 and sweep.count(cfg) == 100_000_000
    assert len(sweep._probe(cfg)) == 32


def test_the_point_count_and_an_estimate_come_first(tmp_path, capsys):
    assert cli.main(["sweep", str(_sweep_file(tmp_path)), "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "2 points, about" in err.splitlines()[0]


def test_a_bad_set_entry_is_named_as_such(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(f'[sweep]\nname = "t"\nbase = "{PAPER}"\nset = ["sim.t_end"]\n[sweep.grid]\n"controller.k1" = [0.4]\n')
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    line = _one_line(capsys)
    assert f"{spec}: sweep.set[0]:" in line


# ------------------------------------------------------------------ 9. resume by fingerprint
def _table_sweep(tmp_path: Path, table: Path) -> Path:
    spec = tmp_path / "t.toml"
    spec.write_text(f'[sweep]\nname = "tab"\nbase = "{scenario.locate("two_link_table")}"\n'
                    f'set = ["sim.t_end=0.3", "metrics.settle_time=0.1", \'reference.file="{table}"\']\nplots = false\n'
                    '[sweep.grid]\n"controller.lambda2" = [5.0, 6.0]\n')
    return spec


def test_a_changed_table_file_is_rerun_and_named(tmp_path):
    from blf_mujoco import sweep

    src = scenario.SCENARIOS_DIR / "data" / "two_link_table.csv"
    table = tmp_path / "table.csv"
    shutil.copy(src, table)
    spec = _table_sweep(tmp_path, table)
    out = tmp_path / "o"
    s1 = sweep.run_sweep(spec, out, workers=1, progress=False)
    assert s1["valid"] == 2 and s1["resumed"] == 0
    assert sweep.run_sweep(spec, out, workers=1, progress=False)["resumed"] == 2
    lines = table.read_text().splitlines()
    table.write_text("\n".join(lines[:-1] + [lines[-1].replace("0.", "0.0", 1)]) + "\n")  # one value changed
    s3 = sweep.run_sweep(spec, out, workers=1, progress=False)
    assert s3["resumed"] == 0 and s3["stale"] == 2 and s3["ran"] == 2
    assert list(s3["stale_reasons"]) == [f"file changed: {table}"]
    assert "rerun" in (out / "summary.md").read_text()


def test_a_point_of_other_code_is_rerun(tmp_path, monkeypatch):
    from blf_mujoco import sweep

    spec, out = _sweep_file(tmp_path), tmp_path / "o"
    assert sweep.run_sweep(spec, out, workers=1, progress=False)["ran"] == 2
    monkeypatch.setattr(batch.points, "code_identity", lambda: "another-version")
    s = sweep.run_sweep(spec, out, workers=1, progress=False)
    assert s["resumed"] == 0 and s["stale"] == 2 and "the code changed" in next(iter(s["stale_reasons"]))


def test_the_code_identity_is_the_same_in_every_process():
    """A resumed batch is another process: its code identity must not depend on the hash seed (it
    did when the shipped folders were hashed in a set's order, so about every other resume reran
    every point as "the code changed")."""
    import os
    import subprocess
    import sys

    code = "from blf_mujoco.batch.points import code_identity; print(code_identity())"
    ids = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**os.environ, "PYTHONHASHSEED": str(seed)}).stdout.strip() for seed in (1, 2, 3, 4)}
    assert len(ids) == 1, ids


def test_a_corrupt_metrics_json_is_rerun_not_a_traceback(tmp_path):
    from blf_mujoco import sweep

    spec, out = _sweep_file(tmp_path), tmp_path / "o"
    sweep.run_sweep(spec, out, workers=1, progress=False)
    runs = sorted(p for p in (out / "runs").iterdir())
    (runs[0] / "metrics.json").write_text("{not json")
    (runs[1] / "metrics.json").write_text('{"status": "ok"}')  # valid JSON, not metrics
    s = sweep.run_sweep(spec, out, workers=1, progress=False)
    assert s["resumed"] == 0 and s["ran"] == 2 and s["stale_reasons"] == {"metrics.json corrupt": 2}
    for r in runs:
        assert json.loads((r / "metrics.json").read_text())["status"] == "ok"
