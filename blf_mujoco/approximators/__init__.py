"""Online approximators of f(q, q'), behind one interface and a registry."""

from blf_mujoco.approximators import lwnn, rbf, zero  # noqa: F401  (register the kinds)
from blf_mujoco.approximators.base import Approximator
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.approximators.registry import (
    APPROXIMATORS,
    ApproximatorContext,
    ApproximatorTable,
    approximator_kinds,
    as_table,
    get_approximator,
    register_approximator,
)

__all__ = [
    "APPROXIMATORS",
    "Approximator",
    "ApproximatorContext",
    "ApproximatorTable",
    "LocallyWeightedNN",
    "approximator_kinds",
    "as_table",
    "get_approximator",
    "register_approximator",
]
