"""Registry of approximators: a scenario names one by ``kind`` in ``[controller.approximator]``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from blf_mujoco.approximators.base import Approximator
from blf_mujoco.schema import StrictModel


@dataclass(frozen=True)
class ApproximatorContext:
    """What a builder may use: sizes, the constraint box for normalisation, the run's generator."""

    n: int  # joints; the input X = [q, q'] has 2n entries, the output n
    x_offset: np.ndarray  # (2n,) centre of the constraint box: [q_center, 0]
    x_scale: np.ndarray  # (2n,) half widths of the box: [b1, b2]
    rng: np.random.Generator
    dt: float  # s, the control period


@dataclass(frozen=True)
class ApproximatorEntry:
    kind: str
    params: type[StrictModel]
    build: Callable[[StrictModel, ApproximatorContext], Approximator]
    description: str


_REGISTRY: dict[str, ApproximatorEntry] = {}


def register_approximator(kind: str, params: type[StrictModel], description: str):
    def deco(build):
        if kind in _REGISTRY:
            raise ValueError(f"approximator {kind!r} registered twice")
        _REGISTRY[kind] = ApproximatorEntry(kind, params, build, description)
        return build

    return deco


def approximator_kinds() -> list[str]:
    return sorted(_REGISTRY)


def get_approximator(kind: str) -> ApproximatorEntry:
    return _REGISTRY[kind]
