"""Exceptions raised by softtip-pin.

Every error the library raises on purpose derives from :class:`SofttipError`.
Errors caused by bad input also derive from :class:`ValueError`, so callers can
catch either. Each carries the offending value and, where it helps, what would
have been accepted, so the message alone tells a person what to change.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "SofttipError",
    "URDFError",
    "FrameNotFoundError",
    "ParameterError",
    "StateError",
    "SimulationError",
    "SimulationInterrupted",
    "BackendNotFoundError",
]


class SofttipError(Exception):
    """Base class of every error raised by softtip-pin."""


class URDFError(SofttipError, ValueError):
    """A robot description that cannot be used, with the file and the fault.

    Args:
        path: The file (or ``"<string>"``) that holds the description.
        fault: One plain sentence describing what is wrong and how to fix it.

    """

    def __init__(self, path: str, fault: str) -> None:
        self.path = str(path)
        self.fault = fault
        super().__init__(f"{self.path}: {fault}")

    def __reduce__(self):  # picklable across worker processes
        return (URDFError, (self.path, self.fault))


class FrameNotFoundError(URDFError):
    """A frame name that does not exist in the model; lists those that do."""

    def __init__(self, path: str, frame: str, available: Iterable[str]) -> None:
        self.frame = frame
        self.available = tuple(available)
        shown = ", ".join(self.available[:40])
        more = "" if len(self.available) <= 40 else f", … ({len(self.available)} in all)"
        super().__init__(
            path,
            f"frame '{frame}' not found; frames: {shown}{more}. "
            "Pass one of them as the tip frame (--tip-frame NAME).",
        )

    def __reduce__(self):
        return (FrameNotFoundError, (self.path, self.frame, self.available))


class ParameterError(SofttipError, ValueError):
    """A parameter outside its allowed range.

    Args:
        name: The parameter's name, as the user wrote it.
        value: The value that was refused.
        allowed: The accepted range or set, in words, with the unit.

    """

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name} = {value!r} is out of range: expected {allowed}")

    def __reduce__(self):
        return (ParameterError, (self.name, self.value, self.allowed))


class StateError(SofttipError, ValueError):
    """A state vector (q, v, tau) with the wrong shape or non-finite entries."""


class SimulationError(SofttipError, RuntimeError):
    """A rollout that had to stop; the partial result travels with the error.

    Attributes:
        time: Simulation time [s] at which the rollout stopped.
        rollout: The partial :class:`~softtip_pin.Rollout` up to that time.

    """

    def __init__(self, message: str, time: float, rollout: object = None) -> None:
        self.time = time
        self.rollout = rollout
        super().__init__(message)

    def __reduce__(self):
        return (SimulationError, (str(self), self.time, self.rollout))


class SimulationInterrupted(SimulationError):
    """Ctrl-C during a rollout; ``rollout`` holds what was simulated up to then."""

    def __reduce__(self):
        return (SimulationInterrupted, (str(self), self.time, self.rollout))


class BackendNotFoundError(SofttipError, ImportError):
    """An optional dependency is missing; the message gives the pip command."""

    def __init__(self, feature: str, package: str, extra: str) -> None:
        self.package = package
        self._args = (feature, package, extra)
        super().__init__(
            f"{feature} needs the optional package '{package}': "
            f"pip install 'softtip-pin[{extra}]'  (or: pip install {package})"
        )

    def __reduce__(self):
        return (BackendNotFoundError, self._args)
