"""softtip-pin: a soft hemispherical fingertip on Pinocchio robot models, and its force control.

The package is six layers, each importing only from those below it (``lint-imports`` checks the
contract in pyproject.toml; docs/architecture.md is the map):

* :mod:`softtip_pin.cli` — the ``softtip`` command, one module a command;
* :mod:`softtip_pin.studies` — sweeps, stability domains, the benchmark, the metrics of a rollout;
* :mod:`softtip_pin.sim` — the closed loop (:func:`simulate`), the compiled kernel's Python side,
  rollouts, scenarios;
* :mod:`softtip_pin.control` — the force controllers, the gains, MiFRENN, the geometry learners;
* :mod:`softtip_pin.physics` — the tip, the surface, the contact laws, the plant, the sensor;
* :mod:`softtip_pin.robot` — the Pinocchio model, URDF checks, the robots by name, IK;

and beneath them all ``exceptions``, ``_io``, ``_validate`` and ``_linalg``. ``softtip_viz`` draws
results; this package never imports it. The names below are the public API.
"""

from . import _compat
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
from .physics.contact import (
    CONTACT_LAWS,
    SoftTip,
    Surface,
    contact_geometry,
    elastic_energy,
    penetration_for_force,
    restitution_force,
)
from .physics.plant import Plant
from .physics.sensors import Sensors
from .robot.arm_params import DEFAULT_ARM, ArmParams, arm_urdf_string, write_arm_urdf
from .robot.ik import IKError, place_tip, solve_contact_pose
from .robot.kinematics import planar_ik
from .robot.model import Arm, load_arm
from .robot.resources import example_robot_data_share, example_robot_urdf, shipped_urdf_path
from .robot.robots import ROBOTS, load_robot, parse_tip_axis
from .robot.urdf_check import URDFSummary, validate_urdf
from .sim.batch import BatchRun, simulate_batch
from .sim.rollout import Rollout
from .sim.simulate import DEFAULT_DT, INTEGRATORS, simulate, zero_torque

__version__ = "0.5.0"  # = pyproject.toml's [project] version (tests/test_release.py)

_compat.install()  # the module paths of 0.1-0.3 (softtip_pin.contact, ...) still import, with a DeprecationWarning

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
    "simulate_batch",
    "BatchRun",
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
