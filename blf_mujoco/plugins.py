"""Components from the user's own code: controllers, approximators, reference kinds and models.

Three ways in, for each of the four registries:

- **by reference in a scenario**: ``kind = "package.module:factory"`` (``model.name`` for a model)
  imports ``package.module`` and uses ``factory``, a builder registered there with the
  registry's decorator (``register_controller``, ``register_approximator``,
  ``register_reference``, ``register_model``); it is then known under that string, so the
  resolved ``scenario.toml`` reruns wherever the module imports. A module that is a file, not on
  the path, can be loaded with ``--plugin path/to/file.py`` (its name is the file's stem).
- **entry points** of installed packages, in the groups ``blf_mujoco.controllers``,
  ``blf_mujoco.approximators``, ``blf_mujoco.references`` and ``blf_mujoco.models``: the entry's
  name is the kind, its object a registered builder (or a module that registers them). They are
  loaded the first time a kind is not found, and by ``blf-mujoco list``.
- ``--plugin MODULE`` (repeatable, on every command): imports the module (a name or a ``.py``
  file) first; sweep workers, local or Dask, import the same plugins before their first run.

:func:`origins` says where each registered entry came from (``blf-mujoco list`` shows it).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from dataclasses import dataclass, replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Literal

from pydantic import create_model

from blf_mujoco.errors import ConfigValueError


@dataclass(frozen=True)
class _Registry:
    module: str  # where the registry lives
    key_field: str  # the entry's own name field ("kind" or "name")
    group: str  # the entry-point group


REGISTRIES = {
    "controllers": _Registry("blf_mujoco.controllers.base", "kind", "blf_mujoco.controllers"),
    "approximators": _Registry("blf_mujoco.approximators.registry", "kind", "blf_mujoco.approximators"),
    "references": _Registry("blf_mujoco.reference", "kind", "blf_mujoco.references"),
    "models": _Registry("blf_mujoco.models", "name", "blf_mujoco.models"),
}

_ORIGIN: dict[tuple[str, str], str] = {}  # (registry, kind) -> where it came from
_LOADED: list[str] = []  # the --plugin specs loaded in this process, in order
_ENTRY_POINTS_LOADED = False


def _table(registry: str) -> dict:
    # Import the package first: it registers the built-in kinds.
    importlib.import_module({"controllers": "blf_mujoco.controllers",
                             "approximators": "blf_mujoco.approximators"}.get(registry, REGISTRIES[registry].module))
    return importlib.import_module(REGISTRIES[registry].module)._REGISTRY


def _snapshot() -> dict[str, set[str]]:
    return {name: set(_table(name)) for name in REGISTRIES}


def _record(before: dict[str, set[str]], origin: str) -> None:
    for name, kinds in _snapshot().items():
        for kind in kinds - before[name]:
            _ORIGIN.setdefault((name, kind), origin)


def _import(spec: str):
    """A module by name, or a ``.py`` file by path (imported under its stem)."""
    if spec.endswith(".py") or "/" in spec or "\\" in spec:
        path = Path(spec).expanduser().resolve()
        if not path.is_file():
            raise ModuleNotFoundError(f"no such plugin file: {spec}")
        name = path.stem
        if name in sys.modules and getattr(sys.modules[name], "__file__", None) == str(path):
            return sys.modules[name]
        spec_ = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec_)
        sys.modules[name] = module
        try:
            spec_.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
        return module
    return importlib.import_module(spec)


def load_plugin(spec: str) -> None:
    """``--plugin SPEC``: import a module (by name, or a ``.py`` file) that registers components.

    Raises ModuleNotFoundError, or whatever the module raises, for the caller to report."""
    before = _snapshot()
    _import(spec)
    _record(before, f"--plugin {spec}")
    if spec not in _LOADED:
        _LOADED.append(spec)


def loaded_plugins() -> list[str]:
    """The ``--plugin`` specs loaded in this process (sweep workers load the same ones)."""
    return list(_LOADED)


def load_entry_points() -> None:
    """Load every entry point of the four groups once (installed packages' components)."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for name, reg in REGISTRIES.items():
        for ep in entry_points(group=reg.group):
            before = _snapshot()
            dist = ep.dist.name if ep.dist is not None else "?"
            obj = ep.load()
            origin = f"entry point {ep.name} ({dist})"
            _record(before, origin)
            if callable(obj) and ep.name not in _table(name):
                _alias(name, ep.name, obj, origin)


def _find_entry(registry: str, obj):
    for entry in _table(registry).values():
        if entry.build is obj:
            return entry
    return None


def _alias(registry: str, alias: str, obj, origin: str):
    """Register the entry built by ``obj`` under ``alias`` too (its params accept that kind)."""
    entry = _find_entry(registry, obj)
    if entry is None:
        raise ConfigValueError("", f"{alias!r} names {obj!r}, which is not registered with the "
                                   f"{registry} registry's decorator")
    reg = REGISTRIES[registry]
    params = entry.params
    if "kind" in params.model_fields:  # the alias is the kind a scenario gives: accept it
        params = create_model(params.__name__, __base__=params, __module__=params.__module__,
                              kind=(Literal[alias], alias))
    aliased = replace(entry, **{reg.key_field: alias, "params": params})
    _table(registry)[alias] = aliased
    _ORIGIN[(registry, alias)] = origin
    return aliased


def ensure(registry: str, kind: Any, key: str) -> None:
    """Make ``kind`` known in ``registry`` if it can be: ``module:factory`` is imported and
    aliased, an unknown plain kind triggers the entry points. Failures are ConfigValueErrors on
    ``key`` (one line naming the scenario's key)."""
    if not isinstance(kind, str) or kind in _table(registry):
        return
    if ":" in kind:
        module_name, _, attr = kind.partition(":")
        try:
            before = _snapshot()
            module = _import(module_name)
            _record(before, f"{module_name} (imported for {kind})")
        except Exception as exc:  # noqa: BLE001 - any import failure is the scenario's error
            raise ConfigValueError(key, f"cannot import {module_name!r} for {kind!r}: "
                                        f"{type(exc).__name__}: {exc}") from None
        obj = getattr(module, attr, None)
        if obj is None:
            raise ConfigValueError(key, f"{module_name!r} has no {attr!r}")
        try:
            _alias(registry, kind, obj, f"{kind} (named in a scenario)")
        except ConfigValueError as exc:
            raise ConfigValueError(key, exc.message) from None
        return
    load_entry_points()


def origins(registry: str) -> dict[str, str]:
    """Where each entry of ``registry`` came from: "built in", "--plugin X", "entry point ...",
    or the ``module:factory`` string that named it."""
    out = {}
    for kind, entry in sorted(_table(registry).items()):
        module = getattr(entry.build, "__module__", "") or ""
        default = "built in" if module.startswith("blf_mujoco") else f"module {module}"
        out[kind] = _ORIGIN.get((registry, kind), default)
    return out
