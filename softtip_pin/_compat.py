"""The module paths of softtip-pin 0.1–0.3, before the layers (0.4.0): each still imports, with a DeprecationWarning.

``import softtip_pin.contact`` (or ``from softtip_pin.controllers import make_controller``) finds
an alias module whose names are those of the modules that now hold them; the classes and
functions are the same objects, so ``isinstance`` and pickles agree. The old paths go in 0.6
(:data:`REMOVED_IN`: deprecated in 0.4.0, kept through 0.5);
CHANGELOG.md lists them, and docs/architecture.md has the table.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings

__all__ = ["OLD_PATHS", "install"]

REMOVED_IN = "0.6"  # the release without the old paths (deprecated in 0.4.0); every message and doc says this one

OLD_PATHS: dict[str, tuple[str, ...]] = {
    "model": ("robot.model",), "robots": ("robot.robots",), "urdf_check": ("robot.urdf_check",),
    "mesh_paths": ("robot.mesh_paths",), "arm_params": ("robot.arm_params",), "ik": ("robot.ik",),
    "kinematics": ("robot.kinematics",), "resources": ("robot.resources",),
    "contact": ("physics.contact", "_linalg"), "plant": ("physics.plant",), "events": ("physics.events",),
    "integrators": ("physics.integrators",), "sensors": ("physics.sensors",),
    "controllers": ("control.controllers", "control.factory", "control.adaptive"), "gains": ("control.gains",),
    "mifrenn": ("control.mifrenn",), "adaptive": ("control.adaptive",), "contact_id": ("control.contact_id",),
    "simulate": ("sim.simulate", "sim.messages"), "kernel": ("sim.kernel",), "rollout": ("sim.rollout",),
    "rollout_log": ("sim.rollout_log",), "scenario": ("sim.scenario",), "prepare": ("sim.prepare",),
    "sweep": ("studies.sweep",), "stability": ("studies.stability",), "bench": ("studies.bench",),
    "metrics": ("studies.metrics",),
    "cli_run": ("cli.run", "cli.flags", "cli.output", "cli.plot", "cli.view", "cli.compare", "cli.sweep",
                "cli.robots", "cli.bench"), "cli_stability": ("cli.stability", "studies.stability"),
    "_table": ("cli._table",), "_signals": ("cli._signals",),
}
"""Old module (under ``softtip_pin.``) -> the modules that hold its names now, searched in order."""


class _Alias(types.ModuleType):
    """An old module path: its attributes are looked up in the new modules."""

    def __init__(self, name: str, targets: tuple[types.ModuleType, ...]) -> None:
        super().__init__(name, f"Deprecated alias of {', '.join(t.__name__ for t in targets)}.")
        self._targets = targets

    def __getattr__(self, attr: str):
        for mod in self._targets:
            if hasattr(mod, attr):
                return getattr(mod, attr)
        raise AttributeError(f"module {self.__name__!r} (now {self._targets[0].__name__!r}) has no attribute {attr!r}")

    def __dir__(self):
        return sorted({n for mod in self._targets for n in dir(mod)})


class _Loader(importlib.abc.Loader):
    def __init__(self, old: str) -> None:
        self.old = old

    def create_module(self, spec):
        new = [f"softtip_pin.{t}" for t in OLD_PATHS[self.old]]
        warnings.warn(f"softtip_pin.{self.old} is now {new[0]}; the old path goes in softtip-pin {REMOVED_IN}",
                      DeprecationWarning, stacklevel=2)
        return _Alias(spec.name, tuple(importlib.import_module(n) for n in new))

    def exec_module(self, module) -> None:
        return None


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        head, _, old = fullname.partition(".")
        if head != "softtip_pin" or old not in OLD_PATHS:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Loader(old))


class _Package(types.ModuleType):
    """The root package: importing an old path never replaces a public name.

    ``softtip_pin.simulate``, the function, outlives ``import softtip_pin.simulate``, which the import
    system would otherwise bind over it.
    """

    def __setattr__(self, name: str, value) -> None:
        if isinstance(value, _Alias) and not isinstance(self.__dict__.get(name, value), types.ModuleType):
            return
        super().__setattr__(name, value)


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (``softtip_pin/__init__.py`` calls it)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
    sys.modules["softtip_pin"].__class__ = _Package
