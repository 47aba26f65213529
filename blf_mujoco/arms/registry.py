"""The model registry: a name, a builder that returns a fresh ``mujoco.MjSpec``, its parameters.

The same spec is compiled separately for the simulated plant and for the controller's nominal model
(:mod:`blf_mujoco.arms.compile`), so the two never share memory. A builder must be a function of its
parameters only (and of the files they name, see ``stamp``): :mod:`blf_mujoco.arms.compile` caches
the compiled models per (model name, parameters, role).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from blf_mujoco.registry import Registry
from blf_mujoco.schema import StrictModel


class NoParams(StrictModel):
    """Models without parameters accept an empty ``[model.params]`` only."""


@dataclass(frozen=True)
class ModelEntry:
    name: str
    build: Callable[[StrictModel], mujoco.MjSpec]
    params: type[StrictModel]
    description: str
    #: ``limits(params) -> {"lower", "upper", "velocity", "effort"}`` per joint (rad, rad/s, N m;
    #: NaN where the source gives none), e.g. from a URDF's <limit>; None: read from the compiled
    #: MJCF (:func:`blf_mujoco.arms.conventions.joint_limits`)
    limits: Callable[[StrictModel], dict[str, np.ndarray]] | None = None
    #: ``stamp(params) -> hashable``: what, besides the parameters, the built spec depends on (the
    #: ``file`` model: the file's size and modification time), part of the compile cache's key
    stamp: Callable[[StrictModel], object] | None = None

    def builder(self, params: StrictModel | None = None) -> mujoco.MjSpec:
        """A fresh MjSpec (default parameters when ``params`` is None); a builder that returns
        anything else is a ConfigValueError on model.name."""
        return MODELS.check_built(self.name, self.build(params if params is not None else self.params()), "model.name")

    def key(self, params: StrictModel | None = None) -> tuple:
        """The cache key of this model with these parameters: (name, parameters as JSON, stamp)."""
        params = params if params is not None else self.params()
        return (self.name, params.model_dump_json(), self.stamp(params) if self.stamp is not None else None)


#: The models (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.models``).
MODELS: Registry[ModelEntry] = Registry("models", "model", key_field="name", group="blf_mujoco.models",
                                        built=("mujoco", "MjSpec"))


def register_model(name: str, description: str, params: type[StrictModel] = NoParams, limits=None, stamp=None):
    """Decorator: register ``build(params) -> MjSpec`` under ``name`` (``limits``, ``stamp``: see
    :class:`ModelEntry`)."""

    def deco(build: Callable[[StrictModel], mujoco.MjSpec]):
        MODELS.add(ModelEntry(name, build, params, description, limits, stamp))
        return build

    return deco


def model_names() -> list[str]:
    return MODELS.kinds()


def get_model(name: str) -> ModelEntry:
    return MODELS.get(name)
