"""The controllers by name (``softtip run --controller NAME``): ``make_controller("mifrenn", arm, plant, ...)``."""

from __future__ import annotations

from ..exceptions import ParameterError
from ..physics.plant import Plant
from ..robot.model import Arm
from .adaptive import AdaptiveController, ForceVelocityController, MiFRENNController
from .controllers import DampingController, ForceController, NominalController, OracleController

__all__ = ["CONTROLLERS", "LEARNERS", "make_controller"]

CONTROLLERS = ("mifrenn", "adaptive", "oracle", "nominal", "damping", "force-velocity")
"""The built-in controllers, the paper's first (docs/controllers.md)."""

LEARNERS = ("mifrenn", "adaptive", "force-velocity")
"""The controllers that learn the plane (MiFRENNSettings: the same learning settings for all three)."""


def make_controller(name: str, arm: Arm, plant: Plant | None = None, **kw) -> ForceController:
    """Build a controller by name (``mifrenn``, ``adaptive``, ``oracle``, ``nominal``, ``damping``)."""
    if name in LEARNERS:
        if name in ("adaptive", "force-velocity"):
            kw.pop("network", None)
            return (AdaptiveController if name == "adaptive" else ForceVelocityController)(arm, **kw)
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
