"""Schema primitives shared by the scenario and by every component's parameter model.

Every table of a scenario is a :class:`StrictModel`: unknown keys are errors, types are strict
(an int is accepted where a float is expected, nothing else is coerced). A per-joint value is a
scalar (broadcast to every joint) or a list of exactly n numbers; fields of that kind carry the
:data:`PER_JOINT` marker and are broadcast by :func:`broadcast_per_joint` once n is known.

Limits that hold for every value of every table (scenario, controller, approximator, reference,
model parameters, injections, sweep files), checked by :func:`check_values` before the schema and
again on every field of a :class:`StrictModel`:

* numbers are finite and ``abs(x) <= 1e12`` (:data:`MAX_ABS_FLOAT`), and a number that is not 0
  has ``abs(x) >= 1e-12`` (:data:`MIN_ABS_FLOAT`): no quantity of a scenario (seconds, radians,
  N m, gains, kg) is meaningful beyond that, larger ones overflow the closed loop and the plots,
  and tinier ones overflow when divided by (a period 2 pi / omega);
* integers satisfy ``abs(n) <= 2**63 - 1`` (:data:`MAX_ABS_INT`, a 64-bit integer), except in a
  field marked :data:`ANY_INT` (:data:`AnySizeInt`: a seed, which numpy's ``SeedSequence`` and so
  Gymnasium's ``reset(seed=...)`` take of any size);
* strings are valid UTF-8 (no lone surrogates, which is how undecodable bytes of a command line
  arrive) and hold no control characters other than tab and newline;
* arrays and tables nest at most :data:`MAX_NESTING` levels deep;
* no dates or times (no key takes one).

Names that become file or folder names are :data:`SafeName`: 1 to 128 letters, digits, ``.``,
``_`` or ``-``, the first a letter or digit (:data:`SAFE_NAME_PATTERN`).
"""

from __future__ import annotations

import datetime
import math
import re
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from blf_mujoco.errors import ConfigValueError

#: Largest magnitude of any number of a scenario (see the module docstring).
MAX_ABS_FLOAT = 1e12
#: Smallest magnitude of a number that is not 0.
MIN_ABS_FLOAT = 1e-12
#: Largest magnitude of any integer (int64).
MAX_ABS_INT = 2**63 - 1
#: Deepest nesting of arrays and tables below the table being validated.
MAX_NESTING = 32
#: A name that is used as a file or folder name (``scenario.name``, ``sweep.name``).
SAFE_NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}"
_LIMIT = f"{MAX_ABS_FLOAT:.0e}".replace("e+", "e")  # "1e12"
_TINY = f"{MIN_ABS_FLOAT:.0e}"  # "1e-12"
_SAFE_NAME = re.compile(SAFE_NAME_PATTERN)
_BAD_CHARS = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")


def plain(value: Any, depth: int = 0) -> Any:
    """``value`` with numpy scalars and arrays (also inside lists, tuples and dicts) as the Python
    numbers and lists they hold, so that a message shows ``0.5``, not ``np.float64(0.5)``."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if depth < MAX_NESTING and isinstance(value, (list, tuple)):
        return [plain(v, depth + 1) for v in value] if isinstance(value, list) else tuple(plain(v, depth + 1) for v in value)
    if depth < MAX_NESTING and isinstance(value, dict):
        return {k: plain(v, depth + 1) for k, v in value.items()}
    return value


def _short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` (numpy scalars as plain numbers), cut to about ``limit`` characters (and safe
    for huge integers)."""
    value = plain(value)
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of about {round(value.bit_length() * 0.30103)} digits"
    try:
        text = repr(value)
    except ValueError:  # e.g. an int too long for str() inside a container
        return f"a {type(value).__name__}"
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text)} characters)"


def is_safe_name(name: str) -> bool:
    """True if ``name`` is a :data:`SafeName`."""
    return isinstance(name, str) and _SAFE_NAME.fullmatch(name) is not None


def check_safe_name(name: str) -> str:
    if not is_safe_name(name):
        raise ValueError(f"must be a safe file name: 1 to 128 letters, digits, '.', '_' or '-', the "
                         f"first a letter or digit (got {_short_repr(name)})")
    return name


#: A str field that is used as a file or folder name: ``name: SafeName``.
SafeName = Annotated[str, AfterValidator(check_safe_name)]


def _value_problem(v: Any, any_int: bool = False) -> str | None:
    """Why a scalar breaks the limits of the module docstring, or None (``any_int``: an integer of
    any size is accepted, the field is :data:`ANY_INT`)."""
    if isinstance(v, bool):
        return None
    if isinstance(v, float):
        if not math.isfinite(v) or abs(v) > MAX_ABS_FLOAT:
            return f"{float(v)!r} is out of range: numbers must be finite with abs(x) <= {_LIMIT}"
        if v != 0 and abs(v) < MIN_ABS_FLOAT:
            return f"{float(v)!r} is out of range: a number that is not 0 must have abs(x) >= {_TINY}"
        return None
    if isinstance(v, int):
        if abs(v) > MAX_ABS_INT and not any_int:
            return f"integer out of range: abs(n) <= 2**63 - 1 (got {_short_repr(v)})"
        return None
    if isinstance(v, str):
        try:
            v.encode("utf-8")
        except UnicodeEncodeError as exc:
            bad = exc.object[exc.start]
            byte = f"byte 0x{ord(bad) - 0xDC00:02x}" if 0xDC80 <= ord(bad) <= 0xDCFF else f"U+{ord(bad):04X}"
            return (f"is not valid UTF-8 text ({byte} at position {exc.start}; a command-line value "
                    f"must be UTF-8)")
        m = _BAD_CHARS.search(v)
        if m:
            return (f"contains the control character {m.group()!r} at position {m.start()} "
                    f"(only tab and newline are allowed)")
        return None
    if isinstance(v, (datetime.date, datetime.time)):  # datetime is a date
        return f"dates and times are not accepted (got {v!r})"
    return None


def _walk(value: Any, key: str, any_int: frozenset[str] = frozenset()) -> tuple[str, str] | None:
    """The first (key, problem) in ``value``, depth first, without recursion; keys as in error
    messages (``a.b[0]``); the keys in ``any_int`` take an integer of any size."""
    stack = [(value, key, 0)]
    while stack:
        v, k, d = stack.pop()
        if isinstance(v, StrictModel):  # validated by its own fields
            continue
        if isinstance(v, dict):
            if d >= MAX_NESTING:
                return k, TOO_DEEP
            items = []
            for name, x in v.items():
                sub = f"{k}.{name}" if k else str(name)
                if isinstance(name, str) and (problem := _value_problem(name)):
                    return sub, f"the key {problem}"
                items.append((x, sub, d + 1))
            stack.extend(reversed(items))
        elif isinstance(v, (list, tuple)):
            if d >= MAX_NESTING:
                return k, TOO_DEEP
            stack.extend(reversed([(x, f"{k}[{i}]", d + 1) for i, x in enumerate(v)]))
        elif problem := _value_problem(v, k in any_int):
            return k, problem
    return None


#: The message for too deep a nesting (also of the TOML parser, which recurses once per level).
TOO_DEEP = f"arrays and tables nest too deeply (at most {MAX_NESTING} levels)"


def check_values(value: Any, key: str = "", any_int: frozenset[str] = frozenset()) -> None:
    """Raise :class:`ConfigValueError` naming the first value of a raw (TOML) ``value`` that breaks
    the limits of the module docstring: numbers, integers, strings, nesting, dates. The dotted keys
    in ``any_int`` (:func:`any_int_keys`) take an integer of any size."""
    found = _walk(value, key, any_int)
    if found:
        raise ConfigValueError(*found)


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


#: Field metadata: an integer of any size is accepted (not only int64). ``seed: AnySizeInt``.
ANY_INT = _Marker("ANY_INT")
AnySizeInt = Annotated[int, ANY_INT]


def any_int_keys(model_cls: type[BaseModel], prefix: str = "") -> frozenset[str]:
    """The dotted keys of ``model_cls``'s :data:`ANY_INT` fields, through its nested models."""
    out: set[str] = set()
    stack = [(model_cls, prefix)]
    while stack:
        cls, pre = stack.pop()
        for name, field in cls.model_fields.items():
            key = f"{pre}.{name}" if pre else name
            if ANY_INT in field.metadata:
                out.add(key)
            elif isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
                stack.append((field.annotation, key))
    return frozenset(out)


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, validate_default=True, allow_inf_nan=False)
    #: Keys a table of this model no longer takes -> the rule that replaced them: such a key is still
    #: an unknown key (:func:`validate_table`), its one line saying the rule.
    retired_keys: ClassVar[dict[str, str]] = {}
    #: The gains ``blf-mujoco tune`` may search, with their ranges (:class:`Tunable`); none by default.
    TUNABLE: ClassVar[dict[str, Tunable]] = {}

    @field_validator("*", mode="after")
    @classmethod
    def _within_limits(cls, value: Any, info: ValidationInfo) -> Any:
        """Every field, of every subclass: the limits of the module docstring (a value converted by
        the schema, e.g. a big int in a float field, is checked here)."""
        field = cls.model_fields.get(info.field_name) if info.field_name else None
        if field is not None and ANY_INT in field.metadata and isinstance(value, int):
            return value
        found = _walk(value, "")
        if found:
            sub, problem = found
            raise ValueError(f"{problem} (at {sub})" if sub else problem)
        return value


class _PerJointMarker:
    def __repr__(self) -> str:
        return "PER_JOINT"


PER_JOINT = _PerJointMarker()

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PerJoint = Annotated[float | list[float], PER_JOINT]
PosPerJoint = Annotated[PositiveFloat | list[PositiveFloat], PER_JOINT]
NonNegPerJoint = Annotated[NonNegativeFloat | list[NonNegativeFloat], PER_JOINT]
#: A per-joint bound that may be left out (then supplied, e.g., by ``constraints.from_model``).
OptPosPerJoint = Annotated[PositiveFloat | list[PositiveFloat] | None, PER_JOINT]
OptPerJoint = Annotated[float | list[float] | None, PER_JOINT]


@dataclass(frozen=True)
class Tunable:
    """A gain that ``blf-mujoco tune`` searches (blf_mujoco/tuning/, docs/tuning.md), declared by a
    parameter model in its ``TUNABLE`` class variable: ``{field: Tunable(...)}``.

    One number per gain is searched in [low, high] (log-uniform when ``log``): with ``relative``
    it multiplies the base table's value (a per-joint list keeps its shape and its ratios, so the
    same range means the same on every arm); otherwise it is the value itself, for every joint."""

    low: float
    high: float
    log: bool = True
    relative: bool = False

    def __post_init__(self):
        if not (0 < self.low < self.high if self.log else self.low < self.high):
            raise ValueError(f"Tunable: need {'0 < ' if self.log else ''}low < high, got [{self.low}, {self.high}]")


def broadcast_per_joint(model: StrictModel, n: int, prefix: str) -> StrictModel:
    """Return a copy of ``model`` whose per-joint fields are lists of length n (recursively)."""
    update: dict[str, Any] = {}
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        key = f"{prefix}.{name}" if prefix else name
        if PER_JOINT in field.metadata:
            if value is None:  # an optional per-joint value left out
                continue
            if isinstance(value, list):
                if len(value) != n:
                    raise ConfigValueError(key, f"expected {n} values (one per joint) or a scalar, "
                                                f"got {len(value)}")
                update[name] = [float(v) for v in value]
            else:
                update[name] = [float(value)] * n
        elif isinstance(value, StrictModel):
            update[name] = broadcast_per_joint(value, n, key)
        elif isinstance(value, list) and value and all(isinstance(v, StrictModel) for v in value):
            update[name] = [broadcast_per_joint(v, n, f"{key}[{i}]") for i, v in enumerate(value)]
    return model.model_copy(update=update)


_UNION_TAGS = {"float", "int", "str", "bool", "constrained-float", "constrained-int"}
#: ``kind`` values of tagged unions: pydantic puts them in error locations, the file does not have them.
_KIND_TAGS: set[str] = set()


def register_kind_tags(*kinds: str) -> None:
    """Declare the ``kind`` values of a discriminated union, so that error keys leave them out."""
    _KIND_TAGS.update(kinds)
_TYPE_ERRORS = {"float_type", "list_type", "int_type", "string_type", "bool_type", "dict_type",
                "model_type", "float_parsing", "int_from_float"}


def _key(loc: tuple, prefix: str) -> str:
    key = prefix
    for p in loc:
        if isinstance(p, int):
            key += f"[{p}]"
        elif p in _UNION_TAGS or p in _KIND_TAGS or p.startswith("list["):
            continue
        else:
            key = f"{key}.{p}" if key else p
    return key


def _format_pydantic_errors(errors: list[dict], prefix: str) -> tuple[str, str]:
    """One (key, message) for the first offending key, choosing the most telling union branch."""
    first = _key(errors[0]["loc"], prefix)
    same = [e for e in errors if _key(e["loc"], prefix).split("[")[0] == first.split("[")[0]]
    telling = [e for e in same if e["type"] not in _TYPE_ERRORS]
    err = telling[0] if telling else same[0]
    key = _key(err["loc"], prefix)
    kind = err["type"]
    if kind == "extra_forbidden":
        return key, "unknown key"
    if kind == "missing":
        return key, "missing required key"
    got = _short_repr(err.get("input"))
    if kind == "value_error":  # our own validators: their message says it all
        return key, err["msg"].removeprefix("Value error, ")
    if not telling and len({e["type"] for e in same}) > 1:
        return key, f"expected a number or a list of numbers, one per joint (got {got})"
    return key, f"{err['msg'].rstrip('.')} (got {got})"


def validate_table(model_cls: type[StrictModel], table: Any, prefix: str) -> StrictModel:
    """Validate a TOML table against ``model_cls``; the first error becomes a ConfigValueError."""
    from pydantic import ValidationError

    if not isinstance(table, dict):
        raise ConfigValueError(prefix, f"expected a table, got {type(table).__name__}")
    check_values(table, prefix, any_int_keys(model_cls, prefix))
    try:
        return model_cls.model_validate(table)
    except ValidationError as exc:
        key, msg = _format_pydantic_errors(exc.errors(), prefix)
        if msg == "unknown key":  # a key the model no longer takes: its own rule, in the same line
            rule = model_cls.retired_keys.get(key[len(prefix) + 1:] if prefix else key)
            msg = f"unknown key: {rule}" if rule else msg
        raise ConfigValueError(key, msg) from None
    except RecursionError:  # check_values bounds the nesting: this is a safety net
        raise ConfigValueError(prefix, TOO_DEEP) from None
