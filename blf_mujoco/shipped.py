"""The data the package ships: the MJCF arms (top-level ``models/``) and the scenarios (top-level
``scenarios/``, with ``sweeps/``, ``benchmarks/`` and ``data/``).

Both folders live at the top of the repository, beside ``blf_mujoco/``; ``pyproject.toml`` maps them
onto the packages ``blf_mujoco.models`` and ``blf_mujoco.scenarios`` (setuptools ``package-dir``), so
a wheel ships them and an editable install reads the repository's folders directly. They are read
only through :mod:`importlib.resources` here: no other module builds a path to them by hand.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["MODELS_DIR", "SCENARIOS_DIR", "SUITES_DIR"]


def _folder(package: str) -> Path:
    # Installed as plain files (wheel or editable): files() is a real folder. Zip imports are not supported.
    root = resources.files(package)
    path = Path(str(root))
    if not path.is_dir():  # pragma: no cover - a zipped install
        raise RuntimeError(f"{package} must be installed as files, not zipped")
    return path


MODELS_DIR = _folder("blf_mujoco.models")  # the shipped MJCF files
SCENARIOS_DIR = _folder("blf_mujoco.scenarios")  # the shipped scenarios (+ sweeps/, benchmarks/, data/)
SUITES_DIR = SCENARIOS_DIR / "benchmarks"  # the shipped benchmark suites

