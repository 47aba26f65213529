"""Components from the user's own code: controllers, approximators, reference kinds and models.

Three ways in, for each registry (:mod:`blf_mujoco.registry`: controllers, approximators,
references, models, compare presets):

- ``--plugin MODULE`` (repeatable, on every command): imports the module (a name or a ``.py``
  file, imported under its stem) first; sweep and benchmark workers, local or Dask, import the
  same plugins before their first run.
- **entry points** of installed packages, in the groups ``blf_mujoco.controllers``,
  ``blf_mujoco.approximators``, ``blf_mujoco.references``, ``blf_mujoco.models`` and
  ``blf_mujoco.presets``: the entry's
  name is the kind, its object a registered builder (or a module that registers them). They are
  loaded the first time a kind is not found, and by ``blf-mujoco list``.
- **by reference in a scenario**: ``kind = "package.module:factory"`` (``model.name`` for a model)
  uses ``factory``, a builder registered in ``package.module`` with the registry's decorator
  (``register_controller``, ``register_approximator``, ``register_reference``,
  ``register_model``); it is then known under that string, so the resolved ``scenario.toml``
  reruns wherever the same module is loaded.

A scenario is data: it never makes code run that the user did not name outside it. A
``module:factory`` kind is accepted only for a module given by its dotted name that is already
loaded (by ``--plugin``, or by an installed entry point: every module those imported) or that the
user allowed (``--allow-import MODULE``, :func:`allow_import`: it is imported when a scenario
names it); a file path (``evil.py:f``) is refused whatever the flags (:func:`ensure`). The factory
is looked up in the module's namespace (no ``__getattr__`` runs) and must be a registered builder.

:meth:`Registry.origin` says where each registered entry came from (``blf-mujoco list`` shows it).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Literal

from pydantic import create_model

from blf_mujoco.errors import ConfigValueError, describe_exception
from blf_mujoco.registry import HOMES, add_resolver, describe_value, registries, registry  # noqa: F401  (describe_value: build.py)

#: The registries a plugin can extend (blf_mujoco.registry.HOMES): controllers, approximators,
#: references, models and compare presets.
REGISTRY_NAMES = tuple(HOMES)
#: The specs loaded in this process, in order (sweep workers load the same): the --plugin ones, and
#: each --allow-import as ``--allow-import=NAME`` (no --plugin spec has that form).
_LOADED: list[str] = []
_ALLOW_SPEC = "--allow-import="
#: Modules that a scenario may name: those --plugin and the entry points imported (with every
#: module they imported in turn), and those allowed by --allow-import.
_LOADED_MODULES: set[str] = set()
_ALLOWED: set[str] = set()
_ENTRY_POINTS_LOADED = False
#: Endings of a module part that is a file, not a module name: refused in a scenario.
_FILE_ENDINGS = (".py", ".pyw", ".pyc", ".pyo", ".pyz", ".so", ".pyd")


def _snapshot() -> dict[str, set[str]]:
    return {name: set(reg.kinds()) for name, reg in registries().items()}


def _record(before: dict[str, set[str]], origin: str) -> None:
    for name, reg in registries().items():
        for kind in set(reg.kinds()) - before[name]:
            reg.note_origin(kind, origin)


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


def _import_tracked(spec: str):
    """:func:`_import`, noting every module it imported as loaded (a scenario may name them)."""
    before = set(sys.modules)
    try:
        module = _import(spec)
    finally:
        _LOADED_MODULES.update(set(sys.modules) - before)
    _LOADED_MODULES.add(module.__name__)
    return module


def load_plugin(spec: str) -> None:
    """``--plugin SPEC``: import a module (by name, or a ``.py`` file) that registers components.

    Raises ModuleNotFoundError, or whatever the module raises (SystemExit included), for the
    caller to report. A spec ``--allow-import=NAME`` (from :func:`loaded_plugins`) allows NAME."""
    if spec.startswith(_ALLOW_SPEC):  # an --allow-import handed to a sweep worker: allowed, not imported
        allow_import(spec[len(_ALLOW_SPEC):])
        return
    before = _snapshot()
    _import_tracked(spec)
    _record(before, f"--plugin {spec}")
    if spec not in _LOADED:
        _LOADED.append(spec)


def loaded_plugins() -> list[str]:
    """The plugin specs of this process, for sweep and benchmark workers to load the same: the
    ``--plugin`` ones, and each ``--allow-import NAME`` as ``--allow-import=NAME`` (a worker then
    imports NAME only for a point that names it, as here)."""
    return list(_LOADED)


def module_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be named as a module in a scenario or by ``--allow-import`` (a file
    path, or not a dotted name of identifiers), or None."""
    if "/" in name or "\\" in name or name.lower().endswith(_FILE_ENDINGS) or name.startswith("~"):
        return (f"{name!r} is a file path, not a module name: no scenario imports a file (load it with "
                f"--plugin FILE and name its kind)")
    if not name or not all(part.isidentifier() for part in name.split(".")):
        return f"{name!r} is not a module name (dotted identifiers, e.g. mypkg.controllers)"
    return None


def allow_import(name: str) -> None:
    """``--allow-import NAME``: a scenario that names ``NAME:factory`` may import module ``NAME``
    (that module only, by its dotted name; it is imported when a scenario names it, and sweep
    workers allow it too). Raises ValueError for a name that is not a module's."""
    problem = module_name_problem(name)
    if problem:
        raise ValueError(problem)
    _ALLOWED.add(name)
    if _ALLOW_SPEC + name not in _LOADED:
        _LOADED.append(_ALLOW_SPEC + name)


def _may_name(module_name: str) -> bool:
    return module_name in _LOADED_MODULES or module_name in _ALLOWED


def load_entry_points() -> None:
    """Load every entry point of the four groups once (installed packages' components)."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for name, reg in registries().items():
        for ep in entry_points(group=reg.group):
            before = _snapshot()
            dist = ep.dist.name if ep.dist is not None else "?"
            modules = set(sys.modules)
            try:
                obj = ep.load()
            finally:  # what an installed package imported, a scenario may name
                _LOADED_MODULES.update(set(sys.modules) - modules)
            _LOADED_MODULES.add(ep.module)
            origin = f"entry point {ep.name} ({dist})"
            _record(before, origin)
            if callable(obj) and ep.name not in reg:
                _alias(name, ep.name, obj, origin)


def _alias(name: str, alias: str, obj, origin: str):
    """Register the entry built by ``obj`` under ``alias`` too (its params accept that kind)."""
    reg = registry(name)
    entry = next((e for e in reg.entries() if getattr(e, "build", None) is obj), None)
    if entry is None:
        raise ConfigValueError("", f"{alias!r} names {obj!r}, which is not registered with the "
                                   f"{name} registry's decorator")
    changes = {}
    params = getattr(entry, "params", None)
    if params is not None and "kind" in params.model_fields:  # the alias is the kind a scenario gives: accept it
        changes["params"] = create_model(params.__name__, __base__=params, __module__=params.__module__,
                                         kind=(Literal[alias], alias))
    return reg.alias(alias, entry, origin, **changes)


def ensure(name: str, kind: Any, key: str) -> None:
    """Make ``kind`` known in ``registry`` if it can be: an unknown plain kind triggers the entry
    points; ``module:factory`` is aliased if ``module`` is loaded (``--plugin``, an entry point)
    or allowed (``--allow-import``: imported now). Failures are ConfigValueErrors on ``key`` (one
    line naming the scenario's key); a file path is refused before anything else."""
    if not isinstance(kind, str):
        return
    module_name, colon, attr = kind.partition(":")
    if colon:
        problem = module_name_problem(module_name)
        if problem:
            raise ConfigValueError(key, f"{kind!r}: {problem}")
    if kind in registry(name):
        return
    if not colon:
        load_entry_points()
        return
    if not _may_name(module_name):
        load_entry_points()  # an installed package's entry point may load it
    if not _may_name(module_name):
        raise ConfigValueError(key, f"{kind!r}: module {module_name!r} is not loaded, and a scenario imports no "
                                    f"code itself: load it with --plugin {module_name}, or let scenarios import "
                                    f"it with --allow-import {module_name} (docs/extending.md)")
    module = sys.modules.get(module_name)
    if module is None:  # allowed, not imported yet: import it now, as --plugin would
        try:
            before = _snapshot()
            module = _import_tracked(module_name)
            _record(before, f"{module_name} (imported for {kind}, --allow-import)")
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - any import failure is the scenario's error
            raise ConfigValueError(key, f"cannot import {module_name!r} for {kind!r}: "
                                        f"{describe_exception(exc)}") from None
    obj = vars(module).get(attr)  # its namespace only: no module __getattr__ runs
    if obj is None:
        raise ConfigValueError(key, f"{module_name!r} has no {attr!r}")
    try:
        _alias(name, kind, obj, f"{kind} (named in a scenario)")
    except ConfigValueError as exc:
        raise ConfigValueError(key, exc.message) from None


def describe_kind(name: str, kind: str) -> str:
    """``'kind'``, with where it came from when it is not built in (:meth:`Registry.describe`)."""
    return registry(name).describe(kind)


add_resolver(ensure)  # every Registry.lookup makes entry points and module:factory kinds known first
