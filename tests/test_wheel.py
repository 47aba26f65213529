"""A wheel install runs a shipped scenario by name from an unrelated folder: the models and the
scenarios are package data, resolved through the package, never through the working directory."""

import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_a_wheel_install_runs_a_shipped_scenario_from_another_folder(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "-w", str(wheels), str(ROOT)], check=True, capture_output=True, cwd=tmp_path)
    (wheel,) = wheels.glob("blf_mujoco-*.whl")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    purelib = Path(subprocess.run([str(env_dir / "bin" / "python"), "-c",
                                   "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  check=True, capture_output=True, text=True).stdout.strip())
    # The dependencies come from this test's environment (a plain path entry: its .pth files, and
    # so the editable install of this checkout, are not processed); the package from the wheel.
    (purelib / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    "--target", str(purelib), str(wheel)], check=True, capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = subprocess.run([str(env_dir / "bin" / "python"), "-c", "import blf_mujoco; print(blf_mujoco.__file__)"],
                           check=True, capture_output=True, text=True, cwd=elsewhere, env=env).stdout
    assert where.startswith(str(purelib)), where  # the wheel's copy, not this checkout
    run = subprocess.run([str(env_dir / "bin" / "python"), "-m", "blf_mujoco", "run", "paper_one_link",
                          "--set", "sim.t_end=0.2", "--set", "metrics.settle_time=0.1", "--out", "out", "--quiet"],
                         capture_output=True, text=True, cwd=elsewhere, env=env)
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in (elsewhere / "out").iterdir()) == [
        ".blf-mujoco.json", "fig1a_errors.png", "fig1b_states.png", "fig1c_f_tilde.png", "metrics.json", "scenario.toml",
        "timeseries.npz"]
    listed = subprocess.run([str(env_dir / "bin" / "python"), "-m", "blf_mujoco", "list"], check=True,
                            capture_output=True, text=True, cwd=elsewhere, env=env).stdout
    assert "paper_one_link_stress" in listed and "sweeps/paper_one_link_random_init" in listed
    # The examples of docs/extending.md ship too, as the package blf_mujoco.examples (issue 18).
    folder = subprocess.run([str(env_dir / "bin" / "python"), "-c", "from importlib.resources import files; "
                             "print(files('blf_mujoco.examples'))"], check=True, capture_output=True, text=True,
                            cwd=elsewhere, env=env).stdout.strip()
    assert folder.startswith(str(purelib)) and {"my_controller.py", "my_arm.xml", "my_arm.toml"} <= set(os.listdir(folder))
