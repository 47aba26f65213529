"""A CBF-QP that does not trust the nominal model: a worst-case margin for a declared model error
(kind ``cbf_robust``; docs/rivals.md).

The filter of :mod:`blf_mujoco.controllers.cbf_qp` with the plant's acceleration declared to be

    q''_true = f0 + A tau + d,     |d_j| <= delta_j + eps |(A tau)_j|        (rad/s^2, per joint)

(f0 = M_n^-1 (passive - bias), A = M_n^-1 of the nominal model). Each CBF condition a q''_j <= c
must hold for every such d (robust CBF, Jankovic 2018, Automatica 96: a worst-case term in the
condition), i.e. a (f0_j + (A tau)_j) + |a| (delta_j + eps |(A tau)_j|) <= c, which is the pair of
linear rows

    (a + eps |a|) A_j tau <= c - a f0_j - |a| delta_j,   (a - eps |a|) A_j tau <= c - a f0_j - |a| delta_j.

A uniform mass and inertia error (M_true = M_n / s, bias likewise, passive forces exact) gives
d = (s - 1) A (tau + passive): eps = |1 - s| covers its A tau part (``mass_error``), delta the rest.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from blf_mujoco.controllers.base import ControllerContext, register_controller
from blf_mujoco.controllers.cbf_qp import CBFQPController, CBFQPParams, build_filter
from blf_mujoco.schema import NonNegPerJoint


class CBFRobustParams(CBFQPParams):
    """``[controller]`` of kind ``cbf_robust``: cbf_qp's keys plus the declared model-error bound."""

    kind: Literal["cbf_robust"] = "cbf_robust"
    #: eps: the relative error of the nominal model's input gain M_n^-1 (0.25: a mass error up to 25 %)
    mass_error: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.25
    delta: NonNegPerJoint = 0.0  # rad/s^2, an absolute bound on the rest of the acceleration error


@register_controller("cbf_robust", CBFRobustParams,
                     "robust CBF-QP: cbf_qp with a worst-case margin for a declared bound on the nominal "
                     "model's acceleration error")
def build_cbf_robust(p: CBFRobustParams, ctx: ControllerContext) -> CBFQPController:
    return build_filter(p, ctx, delta=p.delta, mass_error=p.mass_error)
