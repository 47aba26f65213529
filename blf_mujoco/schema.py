"""Schema primitives shared by the scenario and by every component's parameter model.

Every table of a scenario is a :class:`StrictModel`: unknown keys are errors, types are strict
(an int is accepted where a float is expected, nothing else is coerced). A per-joint value is a
scalar (broadcast to every joint) or a list of exactly n numbers; fields of that kind carry the
:data:`PER_JOINT` marker and are broadcast by :func:`broadcast_per_joint` once n is known.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from blf_mujoco.errors import ConfigValueError


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, validate_default=True, allow_inf_nan=False)


class _PerJointMarker:
    def __repr__(self) -> str:
        return "PER_JOINT"


PER_JOINT = _PerJointMarker()

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PerJoint = Annotated[float | list[float], PER_JOINT]
PosPerJoint = Annotated[PositiveFloat | list[PositiveFloat], PER_JOINT]
NonNegPerJoint = Annotated[NonNegativeFloat | list[NonNegativeFloat], PER_JOINT]


def broadcast_per_joint(model: StrictModel, n: int, prefix: str) -> StrictModel:
    """Return a copy of ``model`` whose per-joint fields are lists of length n (recursively)."""
    update: dict[str, Any] = {}
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        key = f"{prefix}.{name}" if prefix else name
        if PER_JOINT in field.metadata:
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
    got = err.get("input")
    if kind == "value_error":  # our own validators: their message says it all
        return key, err["msg"].removeprefix("Value error, ")
    if not telling and len({e["type"] for e in same}) > 1:
        return key, f"expected a number or a list of numbers, one per joint (got {got!r})"
    return key, f"{err['msg'].rstrip('.')} (got {got!r})"


def validate_table(model_cls: type[StrictModel], table: Any, prefix: str) -> StrictModel:
    """Validate a TOML table against ``model_cls``; the first error becomes a ConfigValueError."""
    from pydantic import ValidationError

    if not isinstance(table, dict):
        raise ConfigValueError(prefix, f"expected a table, got {type(table).__name__}")
    try:
        return model_cls.model_validate(table)
    except ValidationError as exc:
        key, msg = _format_pydantic_errors(exc.errors(), prefix)
        raise ConfigValueError(key, msg) from None
