"""The closed loop's modules import downwards only: the compiled views sit below the loop and the
controllers, so no circle ties the loop to a controller (read from the source, nothing imported)."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "blf_mujoco"


def _imports(path: Path) -> set[str]:
    """The blf_mujoco modules ``path`` imports, at any depth of its code (lazy imports included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("blf_mujoco"):
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("blf_mujoco"))
    return out


def _touches(imports: set[str], module: str) -> bool:
    return any(name == module or name.startswith(module + ".") for name in imports)


def test_the_views_import_no_module_of_the_project():
    assert {m for m in _imports(PKG / "views.py")} == set()


def test_the_step_takes_only_the_kernels_and_the_views():
    allowed = {"blf_mujoco", "blf_mujoco.kernels", "blf_mujoco.views"}
    assert {m for m in _imports(PKG / "phases.py") if not m.startswith("blf_mujoco.views.")} <= allowed


@pytest.mark.parametrize("path", ["controllers/blf.py", "approximators/lwnn.py", "approximators/zero.py"])
def test_a_compiled_form_is_built_from_the_views_not_the_loop(path):
    imports = _imports(PKG / path)
    assert _touches(imports, "blf_mujoco.views")
    assert not _touches(imports, "blf_mujoco.loop") and not _touches(imports, "blf_mujoco.phases")


@pytest.mark.parametrize("path", ["loop.py", "phases.py", "views.py"])
def test_the_loop_reaches_no_controller(path):
    imports = _imports(PKG / path)
    assert not _touches(imports, "blf_mujoco.controllers") and not _touches(imports, "blf_mujoco.approximators")
