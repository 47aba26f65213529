"""Controllers behind one interface (:class:`Controller`) and a registry."""

from blf_mujoco.controllers import blf, cbf_lwnn, cbf_qp, cbf_robust, ctc, ctc_pid, mpc, pd, ppc  # noqa: F401  (register the kinds)
from blf_mujoco.controllers.base import (
    CONTROLLERS,
    Controller,
    ControllerContext,
    controller_kinds,
    get_controller,
    register_controller,
)

__all__ = ["CONTROLLERS", "Controller", "ControllerContext", "controller_kinds", "get_controller", "register_controller"]
