import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


def pytest_collection_modifyitems(config, items):
    if os.environ.get("BLF_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="slow; set BLF_SLOW=1 to run")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def root() -> Path:
    return ROOT


def arm4_urdf(last: float) -> str:
    """A 4-joint URDF arm whose last link weighs ``last`` kg (0.3 in the user's file, 3 in the
    heavier one of issue 19): tests/test_feasibility.py, tests/test_tune.py."""
    masses, efforts, axes = [1.0, 0.8, 0.5, last], [40, 30, 20, 2.5], ["0 0 1", "0 1 0", "0 1 0", "0 1 0"]
    links = "".join(f'''<link name="l{i + 1}"><inertial><origin xyz="0 0 0.1"/><mass value="{m}"/>
      <inertia ixx="{0.01 * m:.4g}" iyy="{0.01 * m:.4g}" izz="{0.002 * m:.4g}" ixy="0" ixz="0" iyz="0"/>
      </inertial></link>''' for i, m in enumerate(masses))
    joints = "".join(f'''<joint name="j{i + 1}" type="revolute"><parent link="{"base" if i == 0 else f"l{i}"}"/>
      <child link="l{i + 1}"/><origin xyz="0 0 {0.0 if i == 0 else 0.2}"/><axis xyz="{axes[i]}"/>
      <limit lower="-2" upper="2" velocity="3" effort="{efforts[i]}"/><dynamics damping="0.05"/></joint>'''
                     for i in range(4))
    return f'<robot name="arm4"><link name="base"/>{links}{joints}</robot>'
