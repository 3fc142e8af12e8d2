"""Named scenarios: every value of the paper scenario in one place.

The excerpt gives no numbers for its simulations, so we chose physically sensible
ones, stated once and kept. They are here, and docs/scenario.md explains each choice.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..control.controllers import ForceGains, MiFRENNSettings, NominalContact, Setpoints
from ..control.factory import LEARNERS, make_controller
from ..exceptions import ParameterError
from ..physics.contact import SoftTip, Surface
from ..physics.events import SUBSTEP_TOL
from ..physics.plant import Plant
from ..physics.sensors import WristSensor
from ..physics.surface import SURFACE_KINDS
from ..robot.model import Arm
from .batch import BatchRun
from .rollout import Rollout
from .simulate import DEFAULT_DT, simulate

__all__ = ["Scenario", "PAPER", "SCENARIOS", "run_scenario", "scenario_run", "ScenarioTask", "controller_name"]


@dataclass(frozen=True)
class Scenario:
    """A complete experiment: plant truth, what the controllers assume, set-points, initial state."""

    name: str = "paper"
    description: str = "the paper scenario: regulate 1 N normal and 0.3 N tangent force from touching at rest"
    # the robot (docs/robots.md): a name of softtip_pin.robot.robots.ROBOTS, or a URDF of your own
    robot: str = "arm3"
    urdf: str | None = None  # [path] a URDF file (then robot is ignored)
    tip_frame: str | None = None  # None: the robot's (a URDF's: "tip")
    tip_axis: tuple[float, float, float] | None = None  # [-] in the tip frame; None: the robot's
    # [-] the axis tip.axis and nominal.axis have been turned onto (by prepare); None: still written for x
    axes_turned_to: tuple[float, float, float] | None = None
    # the plant's truth
    tip: SoftTip = SoftTip(radius=0.015, young_modulus=1.0e5, damping=0.0, friction=1.0, law="seed")
    surface_height: float = 0.0  # [m]
    surface_tilt: float = 0.0  # [rad] unknown to the controllers
    # the shape (docs/model.md): "plane", "sphere" or "cylinder", tangent to that plane at the contact point
    surface_shape: str = "plane"
    surface_radius: float = 0.05  # [m] a sphere's or cylinder's radius (unused by a plane)
    surface_inside: bool = False  # the tip inside the shape: a bowl, a pipe (concave)
    surface_axis: tuple[float, float, float] | None = None  # [-] a cylinder's axis; None: the bend axis (+y)
    # a surface from data (shape "mesh" or "heightmap"; softtip_pin/physics/mesh_surface.py): its file, its pose
    # (a mesh: position, roll-pitch-yaw, scale; a height map: position is the origin (x0, y0, z0)), a height
    # map's grid spacing (dx, dy) [m] and a 16-bit PNG's metres a count
    surface_file: str | None = None
    surface_position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    surface_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad]
    surface_scale: float = 1.0
    surface_spacing: tuple[float, float] | None = None  # [m]
    surface_z_scale: float | None = None  # [m a count]
    # initial state: the tip centre at (x0, z0) with link 3 at theta_p0 from the normal, at rest
    x0: float = 0.55  # [m] contact point's distance from the first joint along the robot's forward direction
    z0: float = 0.015  # [m] = r: touching the plane (p = 0)
    theta_p0: float = 0.3  # [rad] so that the force line (link 3) is not the surface normal
    contact_point: tuple[float, float, float] | None = None  # [m] nominal contact; None: by IK (prepare)
    q0: tuple[float, ...] | None = None  # [rad] start pose; None: by IK (softtip_pin.sim.prepare)
    # what the controllers know and want
    nominal: NominalContact = NominalContact(radius=0.015)
    gains: ForceGains = ForceGains(kv=None, ki_n=None, ki_t=None)  # None: from the model (softtip_pin.control.gains)
    setpoints: Setpoints = Setpoints(f_n=1.0, f_t=0.3, ramp=0.5)
    mifrenn: MiFRENNSettings = MiFRENNSettings()
    duration: float = 5.0  # [s]
    dt: float = DEFAULT_DT  # [s] integration step (divides control_period)
    control_period: float = 1e-3  # [s] the force controller runs at 1 kHz
    sensor: WristSensor = WristSensor()  # the wrist force/torque sensor (ideal, 1 kHz)
    extras: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        from ..exceptions import ParameterError as _PE

        if self.surface_shape not in SURFACE_KINDS:
            raise _PE("surface", self.surface_shape, f"one of {', '.join(SURFACE_KINDS)}")
        if self.surface_shape in ("mesh", "heightmap"):
            if not self.surface_file:
                raise _PE("--surface-file", None, f"a file for --surface {self.surface_shape}")
            if self.surface_shape == "heightmap" and self.surface_spacing is None:
                raise _PE("--surface-spacing", None, "the height map's grid spacing DX DY [m]")
        elif self.surface_shape != "plane":
            if isinstance(self.surface_radius, bool) or not (
                    isinstance(self.surface_radius, (int, float)) and math.isfinite(self.surface_radius)
                    and self.surface_radius > 0.0):
                raise _PE("--surface-radius", self.surface_radius, "a radius > 0 [m]")
            if not self.surface_radius > self.tip.radius:
                raise _PE("--surface-radius", self.surface_radius,
                          f"more than the tip radius {self.tip.radius:g} m: the contact model takes the surface as "
                          "flatter than the tip (docs/model.md, curved surfaces)")
            if self.surface_radius > 1e6:
                raise _PE("--surface-radius", self.surface_radius, "at most 1e6 m (a plane: --surface plane)")
            if self.surface_inside and not self.z0 < self.surface_radius:
                raise _PE("--z0", self.z0, f"less than the radius {self.surface_radius:g} m of the bowl or pipe the "
                          "tip starts in (past its centre the tip would be on the far side)")
        if not (isinstance(self.z0, (int, float)) and math.isfinite(self.z0) and self.z0 > 0.0):
            raise _PE("--z0", self.z0, "a distance > 0 [m] of the tip centre from the surface (z0 <= 0: the tip "
                      "centre would start inside the surface)")

    def surface(self) -> Surface:
        """The true surface: a plane, or a sphere or cylinder tangent to it at the contact point (docs/model.md).

        The plane is ``surface_height`` above the nominal contact point, tilted about it; a curved shape
        of ``surface_radius`` is tangent to that plane there.

        The contact point is ``contact_point`` once :func:`softtip_pin.sim.prepare.prepare` has placed
        the robot, (x0, 0, 0) before (the shipped arm's, whatever the IK finds). A curved shape touches
        the plane at that point from below (convex) or holds it at its bottom (``surface_inside``: a bowl,
        a pipe), so the tip starts touching it exactly as it would the plane; a cylinder's axis is
        ``surface_axis`` (default the bend axis, +y: a circle in the planar arm's x–z plane).
        """
        if self.surface_shape in ("mesh", "heightmap"):
            from ..physics.mesh_surface import cached_surface

            return cached_surface(self.surface_shape, self.surface_file, tuple(self.surface_position),
                                  tuple(self.surface_rpy), float(self.surface_scale),
                                  None if self.surface_spacing is None else tuple(self.surface_spacing),
                                  self.surface_z_scale)
        c = self.contact_point if self.contact_point is not None else (self.x0, 0.0, 0.0)
        flat = Surface.planar(self.surface_height, self.surface_tilt, pivot_x=c[0])
        flat = replace(flat, point=(c[0], c[1], c[2] + self.surface_height))
        if self.surface_shape == "plane":
            return flat
        n, s0, R = flat.n, flat.s0, float(self.surface_radius)
        center = s0 - (-1.0 if self.surface_inside else 1.0) * R * n
        if self.surface_shape == "sphere":
            return Surface.sphere(center, R, self.surface_inside, normal=n)
        axis = np.asarray(self.surface_axis if self.surface_axis is not None else flat.bend_axis, float)
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 0 else axis
        if not abs(float(axis @ n)) < 1e-6:
            raise ParameterError("surface_axis", self.surface_axis, "an axis in the surface's tangent plane at the "
                                 "contact point (perpendicular to its normal)")
        return Surface.cylinder(center, axis, R, self.surface_inside, normal=n)

    def initial_state(self, arm: Arm) -> tuple[np.ndarray, np.ndarray]:
        """(q0, v0) at rest, by inverse kinematics of ``arm`` (:mod:`softtip_pin.robot.ik`).

        The tip axis is at theta_p0 from the vertical, the tip centre O4 above the contact point at
        distance z0 from the true plane along its normal (z0 = r: touching); no link length is assumed.
        """
        if self.q0 is None:
            from .prepare import prepare

            return prepare(self, arm)[0].initial_state(arm)
        return np.array(self.q0, float), np.zeros(arm.nv)

    def prepared(self, arm: Arm | None = None) -> tuple[Scenario, Arm, list[str]]:
        """The scenario fitted to its robot (or ``arm``): see :func:`softtip_pin.sim.prepare.prepare`."""
        from .prepare import prepare

        return prepare(self, arm)

    def with_(self, **changes) -> Scenario:
        """A copy with fields replaced (``tip=``, ``gains=`` … or dotted ``"tip.young_modulus"``)."""
        direct = {k: v for k, v in changes.items() if "." not in k}
        out = replace(self, **direct)
        for key, val in changes.items():
            if "." in key:
                head, attr = key.split(".", 1)
                if not hasattr(out, head):
                    raise ParameterError(key, val, f"a field of Scenario: {list(asdict(self))}")
                out = replace(out, **{head: replace(getattr(out, head), **{attr: val})})
        return out

    def as_dict(self) -> dict:
        """JSON-serialisable parameters."""
        return asdict(self)


PAPER = Scenario()
"""The paper scenario: f_d = 1 N, lambda_d = 0.3 N (mu = 1), r = 15 mm, E = 100 kPa, theta_p0 = 0.3 rad."""

TOUCHDOWN = PAPER.with_(
    name="touchdown", z0=0.035, duration=3.0,
    description="the tip starts 2 cm above the plane, moves down at 5 cm/s, touches and regulates",
    **{"setpoints.approach_speed": 0.05})
"""Touchdown: O4 2 cm higher than touching; the approach ends at the first measured contact."""

STEPS = PAPER.with_(
    name="steps", duration=5.0,
    description="set-point steps: (1 N, 0.3 N), then (1.5 N, 0.45 N) at 2 s, then (0.8 N, -0.2 N) at 3.5 s",
    **{"setpoints.steps": ((2.0, 1.5, 0.45), (3.5, 0.8, -0.2))})

TILT = PAPER.with_(name="tilt", surface_tilt=0.3,
                   description="the plane is tilted by 0.3 rad about the nominal contact point; the controllers "
                               "assume it flat")

ENERGY = PAPER.with_(name="energy", description="the Inoue-Hirai energy law: a normal force plus a torque",
                     **{"tip.law": "energy"})

EXPLORE = PAPER.with_(
    name="explore", duration=4.0,
    description="tactile exploration: from 1.5 s the contact travels along the plane at 2 cm/s (it rolls, then "
                "slides) while the normal force stays regulated",
    **{"setpoints.slide_speed": 0.02, "setpoints.slide_start": 1.5})

NOISY = PAPER.with_(
    name="noisy", sensor=WristSensor(noise=0.01, bias=0.01, cutoff=100.0, seed=1),
    description="the wrist sensor with 10 mN noise, a 10 mN bias and a 100 Hz low-pass",
    **{"gains.contact_threshold": 0.1})

PRESS_SPHERE = PAPER.with_(
    name="press-sphere", surface_shape="sphere", surface_radius=0.05,
    description="the paper scenario on an unknown ball of radius 5 cm: the controllers take it for the plane that "
                "touches it under the tip")
"""The paper scenario on a sphere: the contact rolls over a surface whose normal turns with it."""

CONTOUR = PAPER.with_(
    name="contour", duration=10.0, surface_shape="cylinder", surface_radius=0.05,
    description="tactile exploration of an unknown cylinder of radius 5 cm: from 1.5 s the tip slides over it at "
                "1 cm/s (towards the robot, 5.8 cm of arc) holding 1 N; the surface is then recovered from the "
                "contact points",
    **{"setpoints.slide_speed": -0.01, "setpoints.slide_start": 1.5, "mifrenn.inputs": ("path",),
       "mifrenn.path_sets": 11, "mifrenn.path_range": 0.1, "mifrenn.psi_max": 1.4, "mifrenn.slide_time": 0.15,
       "gains.hold_gain": 3.0})
"""Contour following: the normal turns by 1.1 rad along the traverse (docs/scenario.md)."""

CONTOUR_REPEAT = CONTOUR.with_(
    name="contour-repeat", duration=1.5 + 4 * 7.0,
    description="the contour traverse there and back twice (the commanded speed reverses every 7 s): what a "
                "learner remembers of the surface against what it re-adapts",
    **{"setpoints.slide_period": 7.0})
"""Repeated traversals: a memory of the normal along the path can pay here (docs/mifrenn.md §8)."""

SCENARIOS = {sc.name: sc for sc in (PAPER, TOUCHDOWN, STEPS, TILT, ENERGY, EXPLORE, NOISY, PRESS_SPHERE, CONTOUR,
                                    CONTOUR_REPEAT)}
"""The scenario library: ``softtip run --scenario NAME`` (docs/scenario.md gives every value's reason)."""


class ScenarioTask:
    """A controller of your own, with the scenario's set-points logged beside it.

    ``run_scenario(PAPER, my_fn)`` measures ``my_fn`` against what the scenario asks for: the rollout's
    ``f_n_des`` / ``f_t_des`` are ``scenario.setpoints(t)`` (the 1 N / 0.3 N ramp of the paper), so its
    summary says whether your controller reached them. A controller that reports its own set-points
    (``targets`` or ``setpoints(t)``) is passed to the loop as it is. ``reset``, ``record`` and ``name``
    are forwarded.
    """

    def __init__(self, controller, setpoints) -> None:
        self.controller = controller
        self._setpoints = setpoints

    def __call__(self, t, q, v, sensors):  # noqa: D102
        return self.controller(t, q, v, sensors)

    def setpoints(self, t: float) -> tuple[float, float]:
        """The scenario's ``(f_n_des, f_t_des)`` at time ``t`` [N]."""
        return self._setpoints(t)

    def __getattr__(self, name):
        if name.startswith("__") or name in ("controller", "_setpoints"):
            raise AttributeError(name)
        return getattr(self.controller, name)


def controller_name(controller) -> str:
    """The name a rollout records for a controller: a built-in's name, else its ``name``, ``__name__`` or class."""
    if isinstance(controller, str):
        return controller
    return str(getattr(controller, "name", None) or getattr(controller, "__name__", None) or type(controller).__name__)


def run_scenario(scenario: Scenario, controller="mifrenn", *, arm: Arm | None = None,
                 duration: float | None = None, dt: float | None = None, progress=None,
                 raise_on_error: bool = False, integrator: str = "heun", substep_tol: float | None = None,
                 backend: str | None = None, log_every: int = 1, **controller_kw) -> Rollout:
    """Simulate ``scenario`` under a controller and return the rollout.

    Args:
        scenario: The :class:`Scenario`.
        controller: A built-in's name (``"mifrenn"``, ``"adaptive"``, ``"oracle"``, ``"nominal"``,
            ``"damping"``; ``controller_kw`` go to it), or your own callable
            ``tau = controller(t, q, v, sensors)`` (then no ``controller_kw``). Your own is measured
            against the scenario's set-points (:class:`ScenarioTask`) unless it reports its own.
        arm: The robot (default: the scenario's).
        duration: [s] (default: the scenario's).
        dt: [s] (default: the scenario's).
        progress: Called with the fraction done.
        raise_on_error: Raise :class:`~softtip_pin.SimulationError` on divergence.
        integrator: ``"heun"``, ``"rk4"`` or ``"euler"``.
        substep_tol: See :func:`~softtip_pin.simulate`.
        backend: ``"kernel"`` (default when installed) or ``"python"``.
        log_every: Keep every N-th sample.
        **controller_kw: Overrides for a built-in controller (``gains=``, ``network=``, ...).

    The scenario is first fitted to its robot (or to ``arm``): tip axis, contact point, start
    pose by IK and the gains it leaves ``None`` (:func:`softtip_pin.sim.prepare.prepare`);
    ``meta["scenario"]`` records the fitted scenario and ``meta["notes"]`` what was chosen. Your
    controller gets the same start: ``scenario.prepared()[0]`` holds ``q0`` and the gains, and
    ``scenario.initial_state(arm)`` returns ``(q0, v0)``.

    """
    run = scenario_run(scenario, controller, arm=arm, duration=duration, dt=dt, integrator=integrator,
                       substep_tol=substep_tol, log_every=log_every, **controller_kw)
    return simulate(run.arm, run.tip, run.surface, run.controller, run.q0, run.v0, run.duration, run.dt,
                    plant=run.plant, progress=progress, raise_on_error=raise_on_error, integrator=run.integrator,
                    control_period=run.control_period, sensor=run.sensor, substep_tol=run.substep_tol,
                    backend=backend, log_every=run.log_every, meta=run.meta)


def scenario_run(scenario: Scenario, controller="mifrenn", *, arm: Arm | None = None, duration: float | None = None,
                 dt: float | None = None, integrator: str = "heun", substep_tol: float | None = None,
                 log_every: int = 1, **controller_kw) -> BatchRun:
    """The :func:`~softtip_pin.simulate` call :func:`run_scenario` makes, not run: a :class:`BatchRun`.

    The arguments are :func:`run_scenario`'s; the scenario is fitted to its robot, the plant and the
    controller are built (a new controller object each call). ``simulate_batch([scenario_run(...), ...])``
    runs many at once.
    """
    from .prepare import changed_parameters, robot_label

    if not isinstance(controller, str) and not callable(controller):
        raise ParameterError("controller", controller, "a name (one of mifrenn, adaptive, oracle, nominal, damping) "
                             "or a callable tau = controller(t, q, v, sensors)")
    changed = changed_parameters(SCENARIOS[scenario.name], scenario) if scenario.name in SCENARIOS else []
    scenario, arm, notes = scenario.prepared(arm)
    plant = Plant(arm, scenario.tip, scenario.surface())
    if isinstance(controller, str):
        kw = dict(gains=scenario.gains, setpoints=scenario.setpoints, nominal=scenario.nominal)
        if controller in LEARNERS:  # the same learning gains for all three
            kw["settings"] = scenario.mifrenn
        kw.update(controller_kw)
        ctrl = make_controller(controller, arm, plant, **kw)
    else:
        if controller_kw:
            raise ParameterError(", ".join(controller_kw), "...", "no keyword arguments with a controller of "
                                 "your own (configure it before passing it)")
        ctrl = controller
        if not (hasattr(controller, "targets") or hasattr(controller, "setpoints")) \
                and scenario.setpoints.approach_speed == 0.0:
            ctrl = ScenarioTask(controller, scenario.setpoints)
        elif scenario.setpoints.approach_speed != 0.0:
            notes = [*notes, "set-points not logged: with an approach, only the controller knows when it touched"]
    q0, v0 = scenario.initial_state(arm)
    return BatchRun(arm, scenario.tip, plant.surface, ctrl, q0, v0,
                    duration if duration is not None else scenario.duration,
                    dt if dt is not None else scenario.dt, integrator, plant=plant,
                    control_period=scenario.control_period, sensor=scenario.sensor,
                    substep_tol=SUBSTEP_TOL if substep_tol is None else substep_tol, log_every=log_every,
                    meta={"scenario": scenario.as_dict(), "controller": controller_name(controller), "notes": notes,
                          "robot": robot_label(scenario), "changed": changed})
