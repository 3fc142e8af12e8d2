"""Where the shipped files and example-robot-data's robots are, installed or in a checkout."""

from __future__ import annotations

import importlib.metadata
import importlib.resources
from functools import lru_cache
from pathlib import Path

from ..exceptions import BackendNotFoundError, SofttipError

__all__ = ["shipped_urdf_path", "example_robot_data_share", "example_robot_urdf"]

SHIPPED_URDF = "softtip_arm3.urdf"


def shipped_urdf_path() -> Path:
    """Path of the shipped arm ``softtip_arm3.urdf``, from a wheel or a checkout."""
    try:
        ref = importlib.resources.files("softtip_pin.urdf") / SHIPPED_URDF
        with importlib.resources.as_file(ref) as path:
            if Path(path).is_file():
                return Path(path)
    except ModuleNotFoundError:
        pass
    checkout = Path(__file__).resolve().parents[2] / "urdf" / SHIPPED_URDF  # softtip_pin/robot/ -> the checkout
    if checkout.is_file():
        return checkout
    raise SofttipError(
        f"the shipped {SHIPPED_URDF} is missing from this installation; reinstall: "
        "pip install --force-reinstall softtip-pin"
    )


@lru_cache(maxsize=1)
def example_robot_data_share() -> Path:
    """The ``share`` folder of the example-robot-data wheel (a package dir for ``package://``)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise BackendNotFoundError("example robots", "example-robot-data", "robots") from None
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith("share/example-robot-data/package.xml"):
            return Path(dist.locate_file(f)).resolve().parent.parent
    raise SofttipError("example-robot-data is installed but its share/ folder was not found")


def example_robot_urdf(robot: str, urdf: str) -> Path:
    """Path of ``robots/<robot>/urdf/<urdf>`` in example-robot-data (``"ur_description", "ur5_robot.urdf"``)."""
    path = example_robot_data_share() / "example-robot-data" / "robots" / robot / "urdf" / urdf
    if not path.is_file():
        raise SofttipError(f"example-robot-data has no {robot}/urdf/{urdf}")
    return path
