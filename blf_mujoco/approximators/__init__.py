"""Online approximators of f(q, q'), behind one interface and a registry."""

from blf_mujoco.approximators import lwnn, rbf, zero  # noqa: F401  (register the kinds)
from blf_mujoco.approximators.base import Approximator
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.approximators.registry import (
    ApproximatorContext,
    approximator_kinds,
    get_approximator,
    register_approximator,
)

__all__ = [
    "Approximator",
    "ApproximatorContext",
    "LocallyWeightedNN",
    "approximator_kinds",
    "get_approximator",
    "register_approximator",
]
