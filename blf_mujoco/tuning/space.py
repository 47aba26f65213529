"""The search space of ``blf-mujoco tune``: the gains a controller declares (its parameter model's
``TUNABLE``, :class:`blf_mujoco.schema.Tunable`), overridden or extended by ``--range``, and how
one point of the space becomes a controller table."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import Tunable


@dataclass(frozen=True)
class Gain:
    """One searched number: the controller table's field ``name`` and its range."""

    name: str
    tunable: Tunable

    def describe(self) -> str:
        t = self.tunable
        scale = "x base" if t.relative else ""
        return f"{self.name} in [{t.low:g}, {t.high:g}]{' ' + scale if scale else ''}{' (log)' if t.log else ''}"


def parse_range(text: str) -> tuple[str, Tunable]:
    """``--range NAME=LOW:HIGH[:lin][:rel]`` as (name, Tunable); one-line error otherwise."""
    name, sep, rest = text.partition("=")
    parts = rest.split(":")
    if not sep or not name.strip() or len(parts) < 2:
        raise ConfigValueError("--range", f"expected NAME=LOW:HIGH[:lin][:rel], got {text!r}")
    flags = {p.strip() for p in parts[2:]}
    if flags - {"lin", "rel", "log", "abs"}:
        raise ConfigValueError("--range", f"{text!r}: flags are lin, log, rel, abs; got {sorted(flags - {'lin', 'rel', 'log', 'abs'})}")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigValueError("--range", f"{text!r}: LOW and HIGH must be numbers") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ConfigValueError("--range", f"{text!r}: LOW and HIGH must be finite")
    try:
        t = Tunable(low, high, log="lin" not in flags, relative="rel" in flags)
    except ValueError as exc:
        raise ConfigValueError("--range", f"{text!r}: {str(exc).removeprefix('Tunable: ')}") from None
    return name.strip(), t


def space_for(table: dict, ranges: dict[str, Tunable] | None = None) -> list[Gain]:
    """The gains searched for a controller table: its kind's declared ``TUNABLE``, with ``ranges``
    (``--range``) replacing or adding entries. Each must be a number field of the kind's model."""
    from blf_mujoco import controllers

    kind = table["kind"]
    params = controllers.get_controller(kind).params
    decl = dict(params.TUNABLE)
    for name, t in (ranges or {}).items():
        if name not in params.model_fields or name == "kind":
            raise ConfigValueError("--range", f"{name!r} is not a parameter of controller {kind!r} "
                                              f"(its parameters: {', '.join(k for k in params.model_fields if k != 'kind')})")
        decl[name] = t
    if not decl:
        raise ConfigValueError("--controller", f"controller {kind!r} declares no tunable gains (TUNABLE in its "
                                               f"parameter model): give them with --range NAME=LOW:HIGH")
    return [Gain(k, v) for k, v in decl.items()]


def _base(table: dict, name: str):
    """The base table's value of ``name``, else its model's default (None: neither)."""
    from blf_mujoco import controllers

    if table.get(name) is not None:
        return table[name]
    field = controllers.get_controller(table["kind"]).params.model_fields[name]
    return None if field.is_required() else field.get_default(call_default_factory=True)


def check_bases(table: dict, space: list[Gain]) -> None:
    """A relative gain needs a number (or per-joint numbers) to multiply."""
    for g in space:
        if not g.tunable.relative:
            continue
        b = _base(table, g.name)
        if b is None or isinstance(b, bool) or not (isinstance(b, (int, float)) or
                                                     (isinstance(b, list) and all(isinstance(x, (int, float)) for x in b))):
            raise ConfigValueError("--range", f"{g.name!r} is searched relative to the base table's value, but "
                                              f"the table has none: give an absolute range (--range "
                                              f"{g.name}=LOW:HIGH)")


def apply(table: dict, space: list[Gain], values: dict[str, float]) -> dict:
    """The controller table at one point of the space: each relative gain the base value times its
    factor (per joint, keeping the list), each absolute gain the value itself."""
    out = copy.deepcopy(table)
    for g in space:
        v = float(values[g.name])
        if g.tunable.relative:
            b = _base(table, g.name)
            out[g.name] = [float(x) * v for x in b] if isinstance(b, list) else float(b) * v
        else:
            out[g.name] = v
    return out


def relative_of(table: dict, tuned: dict, space: list[Gain]) -> dict[str, object]:
    """What the tuned table changed, for the summary: each gain's value (relative ones as the factor)."""
    out = {}
    for g in space:
        if g.tunable.relative:
            b, t = _base(table, g.name), tuned[g.name]
            out[g.name] = (t[0] / b[0] if isinstance(t, list) else t / b) if b else None
        else:
            out[g.name] = tuned[g.name]
    return out
