"""``--set dotted.key=value`` overrides: parsed as TOML values and applied to the raw tables
before validation."""

from __future__ import annotations

import tomllib
from typing import Any

from blf_mujoco.errors import ConfigValueError, ScenarioError, printable
from blf_mujoco.scenario.toml_io import _int_too_long, _is_int_limit
from blf_mujoco.schema import TOO_DEEP


def parse_override(text: str) -> tuple[str, Any]:
    """``dotted.key=value`` -> (key, value); the value is read as TOML, else taken as a string.

    Raises ValueError for a malformed override, and :class:`ConfigValueError` (a ValueError) naming
    the key for a value that is TOML but cannot be used (an integer too long, too deep a nesting).
    """
    if "=" not in text:
        raise ValueError(f"--set '{_show(text)}': expected dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not p.strip() for p in key.split(".")):
        raise ValueError(f"--set '{_show(text)}': empty key")
    try:
        parsed = tomllib.loads(f"v = {raw}")
        value = parsed["v"] if len(parsed) == 1 else raw.strip()  # "1\nk = 2" is not one value
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    except RecursionError:
        raise ConfigValueError(key, TOO_DEEP) from None
    except ValueError as exc:
        if not _is_int_limit(exc):
            raise
        raise ConfigValueError(key, _int_too_long()) from None
    return key, value


def _show(override: str, limit: int = 100) -> str:
    """An override as shown in messages and in the ``source`` of a scenario: printable, one line,
    long values cut."""
    text = printable(override)
    return text if len(text) <= limit else f"{text[:limit - 30]}...({len(override)} characters)"


def apply_overrides(table: dict, overrides: list[tuple[str, Any]], source: str) -> None:
    for key, value in overrides:
        parts = key.split(".")
        node = table
        for i, p in enumerate(parts[:-1]):
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise ScenarioError(source, ".".join(parts[: i + 1]), "is a value, not a table: "
                                    f"cannot set {key}")
            node = child
        node[parts[-1]] = value

