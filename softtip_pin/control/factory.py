"""The controllers by name (``softtip run --controller NAME``): ``make_controller("mifrenn", arm, plant, ...)``."""

from __future__ import annotations

from ..exceptions import ParameterError
from ..physics.plant import Plant
from ..robot.model import Arm
from .adaptive import AdaptiveController, MiFRENNController
from .controllers import DampingController, ForceController, NominalController, OracleController

__all__ = ["CONTROLLERS", "make_controller"]

CONTROLLERS = ("mifrenn", "adaptive", "oracle", "nominal", "damping")
"""The built-in controllers, the paper's first (docs/controllers.md)."""


def make_controller(name: str, arm: Arm, plant: Plant | None = None, **kw) -> ForceController:
    """Build a controller by name (``mifrenn``, ``adaptive``, ``oracle``, ``nominal``, ``damping``)."""
    if name in ("mifrenn", "adaptive"):
        if name == "adaptive":
            kw.pop("network", None)
            return AdaptiveController(arm, **kw)
        return MiFRENNController(arm, **kw)
    kw.pop("settings", None)
    kw.pop("network", None)
    if name == "oracle":
        if plant is None:
            raise ParameterError("plant", None, "the true Plant (the oracle reads its geometry)")
        return OracleController(arm, plant, **kw)
    if name == "nominal":
        return NominalController(arm, **kw)
    if name == "damping":
        return DampingController(arm, **kw)
    raise ParameterError("controller", name, f"one of {CONTROLLERS}")
