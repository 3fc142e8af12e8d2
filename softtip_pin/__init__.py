"""softtip-pin: a soft hemispherical fingertip on Pinocchio robot models, and its force control.

The layers, bottom up: the robot model (:func:`load_arm`), the soft contact
(:mod:`softtip_pin.contact`), the constrained plant and simulator
(:func:`simulate`), the MiFRENN network (:mod:`softtip_pin.mifrenn`) and the force
controllers (:mod:`softtip_pin.controllers`). ``softtip_viz`` draws results; this
package never imports it.
"""

from .arm_params import DEFAULT_ARM, ArmParams, arm_urdf_string, write_arm_urdf
from .contact import (
    CONTACT_LAWS,
    SoftTip,
    Surface,
    contact_geometry,
    elastic_energy,
    penetration_for_force,
    restitution_force,
)
from .exceptions import (
    BackendNotFoundError,
    FrameNotFoundError,
    ParameterError,
    SimulationError,
    SimulationInterrupted,
    SofttipError,
    StateError,
    URDFError,
)
from .ik import IKError, place_tip, solve_contact_pose
from .kinematics import planar_ik
from .model import Arm, load_arm
from .plant import Plant
from .resources import example_robot_data_share, example_robot_urdf, shipped_urdf_path
from .robots import ROBOTS, load_robot, parse_tip_axis
from .rollout import Rollout
from .simulate import DEFAULT_DT, INTEGRATORS, Sensors, simulate, zero_torque
from .urdf_check import URDFSummary, validate_urdf

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "Arm",
    "CONTACT_LAWS",
    "DEFAULT_DT",
    "INTEGRATORS",
    "Plant",
    "Rollout",
    "Sensors",
    "SoftTip",
    "Surface",
    "contact_geometry",
    "elastic_energy",
    "penetration_for_force",
    "planar_ik",
    "restitution_force",
    "simulate",
    "zero_torque",
    "ArmParams",
    "DEFAULT_ARM",
    "BackendNotFoundError",
    "FrameNotFoundError",
    "ParameterError",
    "SimulationError",
    "SimulationInterrupted",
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
    "IKError",
    "ROBOTS",
    "load_robot",
    "parse_tip_axis",
    "place_tip",
    "solve_contact_pose",
]
