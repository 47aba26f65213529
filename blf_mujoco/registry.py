"""One registry type behind every extensible set of the tool: controllers, approximators, reference
kinds, models (arms) and compare presets.

A :class:`Registry` holds entries under a key (a controller's ``kind``, a model's ``name``), says
where each came from (:meth:`Registry.origin`: built in, ``--plugin X``, an entry point, or the
``module:factory`` string a scenario named), has an entry-point group through which an installed
package adds entries without editing this one (:mod:`blf_mujoco.plugins` loads them), and fails
the same way everywhere: :meth:`Registry.get` raises ``KeyError("unknown controller 'x'; known:
...")``, :meth:`Registry.lookup` a one-line :class:`ConfigValueError` on the scenario key that named
it, and :meth:`Registry.validate` checks a kind's table against its parameter model once.

Each domain makes its registry beside its base type and keeps its own decorator, which builds its
entry and calls :meth:`Registry.add` (``register_controller``, ``register_approximator``,
``register_reference``, ``register_model``, ``register_preset``). :func:`registry` finds one by
name, importing its home package first so that the built-in entries are there.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any, Generic, TypeVar

from blf_mujoco.errors import ConfigValueError

E = TypeVar("E")

#: Each registry's name -> the package whose import registers its built-in entries.
HOMES = {
    "controllers": "blf_mujoco.controllers",
    "approximators": "blf_mujoco.approximators",
    "references": "blf_mujoco.references",
    "models": "blf_mujoco.arms",
    "presets": "blf_mujoco.presets",
}
_ALL: dict[str, Registry] = {}
#: What :meth:`Registry.lookup` asks first to make a key known (an installed package's entry point,
#: a ``module:factory`` kind): each ``resolve(registry_name, key, field)`` in turn.
#: :mod:`blf_mujoco.plugins` adds its ``ensure`` when it is imported (``blf_mujoco/__init__.py``
#: imports it), so that this module stays below the plugin machinery it serves.
_RESOLVERS: list[Callable[[str, Any, str], None]] = []


def add_resolver(resolve: Callable[[str, Any, str], None]) -> None:
    """Have :meth:`Registry.lookup` call ``resolve(registry_name, key, field)`` before it looks."""
    if resolve not in _RESOLVERS:
        _RESOLVERS.append(resolve)


class Registry(Generic[E]):
    """Entries of one kind by key, with their origins.

    Parameters: ``name`` the registry's (plural, e.g. ``"controllers"``, one of :data:`HOMES`),
    ``noun`` the singular used in messages, ``key_field`` the entry's attribute holding its key,
    ``group`` the entry-point group, ``built`` the (module, class) its builders return (or None),
    ``check`` an optional ``check(entry)`` run at :meth:`add` (raises ValueError).
    """

    def __init__(self, name: str, noun: str, *, key_field: str = "kind", group: str,
                 built: tuple[str, str] | None = None, check: Callable[[E], None] | None = None):
        if name not in HOMES:
            raise ValueError(f"registry {name!r} has no home package in blf_mujoco.registry.HOMES")
        if name in _ALL:
            raise ValueError(f"registry {name!r} made twice")
        self.name, self.noun, self.key_field, self.group = name, noun, key_field, group
        self.built, self._check = built, check
        self._entries: dict[str, E] = {}
        self._origins: dict[str, str] = {}
        _ALL[name] = self

    # ---------------------------------------------------------------------------- filling it
    def add(self, entry: E, origin: str | None = None) -> E:
        """Register ``entry`` under its key; a key registered twice is a ValueError."""
        key = getattr(entry, self.key_field)
        if key in self._entries:
            raise ValueError(f"{self.noun} {key!r} registered twice")
        if self._check is not None:
            self._check(entry)
        self._entries[key] = entry
        if origin is not None:
            self._origins[key] = origin
        return entry

    def alias(self, alias: str, entry: E, origin: str, **changes: Any) -> E:
        """``entry`` registered under ``alias`` as well (its key field and ``changes`` replaced)."""
        aliased = replace(entry, **{self.key_field: alias, **changes})
        self._entries[alias] = aliased
        self._origins[alias] = origin
        return aliased

    def note_origin(self, key: str, origin: str) -> None:
        """Say where ``key`` came from, unless that is known already (the first word stands)."""
        self._origins.setdefault(key, origin)

    def remove(self, key: str) -> None:
        """Forget ``key`` (tests that register a throw-away entry end with this)."""
        self._entries.pop(key, None)
        self._origins.pop(key, None)

    # ---------------------------------------------------------------------------- reading it
    def kinds(self) -> list[str]:
        """The keys, sorted."""
        return sorted(self._entries)

    def keys_in_order(self) -> list[str]:
        """The keys in the order they were registered (presets keep their order in tables)."""
        return list(self._entries)

    def __contains__(self, key: object) -> bool:
        return key in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.kinds())

    def __len__(self) -> int:
        return len(self._entries)

    def entries(self) -> list[E]:
        return [self._entries[k] for k in self.kinds()]

    def known(self) -> str:
        return ", ".join(self.kinds())

    def get(self, key: str) -> E:
        """The entry, or ``KeyError("unknown <noun> 'key'; known: ...")``."""
        try:
            return self._entries[key]
        except (KeyError, TypeError):
            raise KeyError(f"unknown {self.noun} {key!r}; known: {self.known()}") from None

    def lookup(self, key: Any, field: str) -> E:
        """The entry for a key a scenario (or a command) gave in ``field``: installed packages' entry
        points and ``module:factory`` kinds are tried first (the resolvers: :func:`add_resolver`,
        :func:`blf_mujoco.plugins.ensure`); an unknown key is one line on ``field``."""
        for resolve in _RESOLVERS:
            resolve(self.name, key, field)
        if not isinstance(key, str) or key not in self._entries:
            raise ConfigValueError(field, f"unknown {self.noun} {key!r}; known: {self.known()}")
        return self._entries[key]

    def validate(self, table: Any, field: str):
        """``(entry, params)``: the entry named by ``table[key_field]`` and ``table`` validated
        against its parameter model (strict: unknown keys and wrong types are one line under
        ``field``). The one place a kind's table is validated."""
        from blf_mujoco.schema import StrictModel, validate_table

        if isinstance(table, StrictModel):  # validated already (a nested table checked at load)
            return self.get(getattr(table, self.key_field)), table
        if not isinstance(table, dict):
            raise ConfigValueError(field, f"must be a table with a {self.key_field!r} key")
        entry = self.lookup(table.get(self.key_field), f"{field}.{self.key_field}" if field else self.key_field)
        return entry, validate_table(entry.params, table, field)

    def origin(self, key: str) -> str:
        """Where ``key`` came from: "built in", "--plugin X", "entry point N (dist)", "module M",
        or the ``module:factory`` string that named it."""
        if key in self._origins:
            return self._origins[key]
        build = getattr(self._entries.get(key), "build", None)
        module = getattr(build, "__module__", "") or ""
        return "built in" if module.startswith("blf_mujoco") else f"module {module}"

    def origins(self) -> dict[str, str]:
        return {key: self.origin(key) for key in self.kinds()}

    def describe(self, key: str) -> str:
        """``'kind'``, with where it came from when it is not built in: ``'sat_pd' (--plugin x.py)``."""
        origin = self.origin(key) if key in self._entries else "built in"
        return f"{key!r}" if origin == "built in" else f"{key!r} ({origin})"

    def check_built(self, key: str, obj: Any, field: str):
        """``obj``, what the builder of ``key`` returned, if it is what this registry's builders
        return; else one line on ``field`` saying what it returned and what was expected."""
        if self.built is None:
            return obj
        module, cls = self.built
        if not isinstance(obj, getattr(importlib.import_module(module), cls)):
            raise ConfigValueError(field, f"the builder of {self.describe(key)} returned {describe_value(obj)}; "
                                          f"expected a {module}.{cls}")
        return obj

    def __repr__(self) -> str:
        return f"Registry({self.name!r}, {len(self)} entries)"


def describe_value(obj) -> str:
    """``None``, or the type and a short repr: ``str 'oops'``."""
    if obj is None:
        return "None"
    text = repr(obj)
    return f"{type(obj).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def registry(name: str) -> Registry:
    """The registry called ``name`` (one of :data:`HOMES`), its built-in entries registered."""
    if name not in HOMES:
        raise KeyError(f"unknown registry {name!r}; known: {', '.join(HOMES)}")
    importlib.import_module(HOMES[name])
    return _ALL[name]


def registries() -> dict[str, Registry]:
    """Every registry by name, each with its built-in entries."""
    return {name: registry(name) for name in HOMES}
