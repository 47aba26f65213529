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
