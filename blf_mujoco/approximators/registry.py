"""Registry of approximators: a scenario names one by ``kind`` in ``[controller.approximator]``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import PlainSerializer

from blf_mujoco.approximators.base import Approximator
from blf_mujoco.registry import Registry
from blf_mujoco.schema import StrictModel


@dataclass(frozen=True)
class ApproximatorContext:
    """What a builder may use: sizes, the constraint box for normalisation, the run's generator."""

    n: int  # joints; the input X = [q, q'] has 2n entries, the output n
    x_offset: np.ndarray  # (2n,) centre of the constraint box: [q_center, 0]
    x_scale: np.ndarray  # (2n,) half widths of the box: [b1, b2]
    rng: np.random.Generator
    dt: float  # s, the control period


#: A controller's ``[controller.approximator]`` field: the table as given (validated by
#: :data:`APPROXIMATORS` when the scenario is loaded, and then held as its parameter model). It is
#: written out as the table that was given (the keys set, not the defaults), so that a resolved
#: scenario.toml reads back to the same approximator.
def as_table(value: dict[str, Any] | StrictModel) -> dict[str, Any]:
    """An :data:`ApproximatorTable` as the table that was given (keys set, defaults left out)."""
    return value if isinstance(value, dict) else value.model_dump(mode="python", exclude_unset=True)


ApproximatorTable = Annotated[dict[str, Any] | StrictModel, PlainSerializer(as_table, return_type=dict)]


@dataclass(frozen=True)
class ApproximatorEntry:
    kind: str
    params: type[StrictModel]
    build: Callable[[StrictModel, ApproximatorContext], Approximator]
    description: str


#: The approximators (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.approximators``).
APPROXIMATORS: Registry[ApproximatorEntry] = Registry(
    "approximators", "approximator", group="blf_mujoco.approximators",
    built=("blf_mujoco.approximators.base", "Approximator"))


def register_approximator(kind: str, params: type[StrictModel], description: str):
    """Decorator: register ``build(params, ctx) -> Approximator`` under ``kind``."""

    def deco(build):
        APPROXIMATORS.add(ApproximatorEntry(kind, params, build, description))
        return build

    return deco


def approximator_kinds() -> list[str]:
    return APPROXIMATORS.kinds()


def get_approximator(kind: str) -> ApproximatorEntry:
    return APPROXIMATORS.get(kind)
