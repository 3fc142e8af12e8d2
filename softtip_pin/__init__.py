"""softtip-pin: a soft hemispherical fingertip on Pinocchio robot models, and its force control.

The layers, bottom up: the robot model (:func:`load_arm`), the soft contact
(:mod:`softtip_pin.contact`), the constrained plant and simulator
(:func:`simulate`), the MiFRENN network (:mod:`softtip_pin.mifrenn`) and the force
controllers (:mod:`softtip_pin.controllers`). ``softtip_viz`` draws results; this
package never imports it.
"""

from .arm_params import DEFAULT_ARM, ArmParams, arm_urdf_string, write_arm_urdf
from .exceptions import (
    BackendNotFoundError,
    FrameNotFoundError,
    ParameterError,
    SimulationError,
    SofttipError,
    StateError,
    URDFError,
)
from .model import Arm, load_arm
from .resources import example_robot_data_share, example_robot_urdf, shipped_urdf_path
from .urdf_check import URDFSummary, validate_urdf

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "Arm",
    "ArmParams",
    "DEFAULT_ARM",
    "BackendNotFoundError",
    "FrameNotFoundError",
    "ParameterError",
    "SimulationError",
    "SofttipError",
    "StateError",
    "URDFError",
    "URDFSummary",
    "arm_urdf_string",
    "example_robot_data_share",
    "example_robot_urdf",
    "load_arm",
    "shipped_urdf_path",
    "validate_urdf",
    "write_arm_urdf",
]
