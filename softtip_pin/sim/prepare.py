r"""Fit a scenario to a robot: tip axis, contact point, start pose (IK) and gains (from the model).

A :class:`~softtip_pin.sim.scenario.Scenario` is written for a tip axis along the tip frame's x
(the shipped arm's link 3) and leaves open what depends on the robot:

* **the tip axis** — ``Scenario.tip_axis`` when given (``--tip-axis``), else the robot's default.
  The scenario's ``tip.axis`` and ``nominal.axis`` are turned by the rotation that takes x onto it,
  so an axis offset written for the planar arm (true against nominal) keeps its meaning
  (:func:`fit_tip_axis`; ``Scenario.axes_turned_to`` records the turn, so fitting twice is harmless);
* **the contact point** — where the nominal plane (normal +z) touches: ``x0`` along the robot's
  forward direction from its first joint, at height 0, or under the tip wherever a robot with too
  few joints has to put it (:func:`softtip_pin.robot.ik.place_tip`);
* **the start pose** — the tip centre at distance ``z0`` from the *true* plane along its normal,
  vertically above the contact point, with the tip axis at ``theta_p0`` from the nominal normal
  (the convention the paper scenario always had);
* **the gains** left ``None`` — :func:`softtip_pin.control.gains.model_gains` at that pose;
* **the tip radius** — the sphere a URDF draws at its tip frame, when it has one (:func:`fit_tip_radius`).

:func:`prepare` returns a scenario with all of it filled in, which is what a rollout's
``meta["scenario"]`` records.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..exceptions import SofttipError
from ..robot.ik import IKError, place_tip, solve_contact_pose
from ..robot.model import Arm

__all__ = ["prepare", "rotation_x_to", "fit_tip_axis", "fit_tip_radius"]


def rotation_x_to(a) -> np.ndarray:
    """The smallest rotation taking +x onto the unit vector ``a`` (a half turn about z for −x)."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    x = np.array([1.0, 0.0, 0.0])
    v = np.cross(x, a)
    c = float(x @ a)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([-1.0, -1.0, 1.0])
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _turned(axis, R) -> tuple[float, float, float]:
    out = R @ np.asarray(axis, float)
    return tuple(float(c) for c in out)


def fit_tip_axis(sc, default_axis=(1.0, 0.0, 0.0)):
    """``sc`` with its tip and nominal axes turned onto its tip axis (``sc.tip_axis``, else ``default_axis``).

    ``tip.axis`` and ``nominal.axis`` are written for a tip axis along x; they are turned by
    :func:`rotation_x_to` of the chosen axis. ``Scenario.axes_turned_to`` records the axis they were
    last turned onto, so fitting twice changes nothing, and fitting a fitted scenario to another axis
    undoes the first turn (a user's ``tip_axis=`` is honoured whenever it is given).
    """
    from ..robot.robots import parse_tip_axis

    axis = parse_tip_axis(sc.tip_axis if sc.tip_axis is not None else default_axis)
    done = sc.axes_turned_to
    if done is not None and np.allclose(done, axis, rtol=0.0, atol=1e-15):
        return replace(sc, tip_axis=axis)
    R = rotation_x_to(axis) @ (rotation_x_to(done).T if done is not None else np.eye(3))
    return replace(sc, tip_axis=axis, axes_turned_to=axis,
                   tip=replace(sc.tip, axis=_turned(sc.tip.axis, R)),
                   nominal=replace(sc.nominal, axis=_turned(sc.nominal.axis, R)))


def fit_tip_radius(sc, arm: Arm):
    """``(scenario, note)``: the tip radius the URDF draws at the tip frame, carried to the simulation.

    A URDF whose tip frame is a link with a ``<sphere>`` visual at its origin (``softtip urdf
    --tip-radius 0.02`` writes one) declares the tip it was designed with. That radius becomes the
    controllers' ``nominal.radius`` and, unless the scenario asks for another true tip (``--radius``,
    a mismatch study), the true ``tip.radius``; ``z0`` moves by the change of the nominal radius
    (z0 = r still starts touching). Fitting twice changes nothing. ``note`` says what was done
    (``""``: nothing).
    """
    r_urdf = arm.tip_sphere_radius
    r_nom = sc.nominal.radius
    if r_urdf is None or r_urdf == r_nom:
        return sc, ""
    mismatch = sc.tip.radius != r_nom
    sc = replace(sc, tip=sc.tip if mismatch else replace(sc.tip, radius=r_urdf),
                 nominal=replace(sc.nominal, radius=r_urdf), z0=sc.z0 + (r_urdf - r_nom))
    true = f"the true tip stays {sc.tip.radius * 1e3:.4g} mm (--radius)" if mismatch else "true and nominal"
    return sc, (f"tip radius {r_urdf * 1e3:.4g} mm from the sphere the URDF draws at '{arm.tip_frame}' ({true}; "
                f"z0 = {sc.z0:.4g} m)")


def _is_robot(spec, path) -> bool:
    """True when ``path`` is the URDF of the known robot ``spec``."""
    from pathlib import Path

    from ..robot.robots import robot_urdf

    try:
        return Path(robot_urdf(spec)).resolve() == Path(path).resolve()
    except (OSError, SofttipError):
        return False


def prepare(scenario, arm: Arm | None = None):
    """The scenario fitted to its robot (or to ``arm``), and the arm.

    Args:
        scenario: A :class:`~softtip_pin.sim.scenario.Scenario`.
        arm: A loaded robot; default: the scenario's ``robot`` / ``urdf`` and ``tip_frame``.

    Returns:
        ``(scenario, arm, notes)``: the scenario with ``tip_axis``, ``contact_point``, ``q0`` and
        every gain set (values already set are kept), the arm, and sentences saying what was chosen.

    Raises:
        IKError: The tip cannot touch the plane at θp0.

    """
    from ..control.gains import model_gains
    from ..robot.robots import ROBOTS, load_robot

    spec = None
    sc = scenario
    if arm is None:
        arm, spec = load_robot(scenario.robot, urdf=scenario.urdf, tip_frame=scenario.tip_frame)
        if scenario.urdf is not None:
            spec = None  # a URDF of the user's: no home pose, tip axis x unless given
    elif scenario.urdf is None:
        # an arm of the caller's: which known robot is it? (by its file, so the right axis and home apply)
        spec = next((s for s in ROBOTS.values() if _is_robot(s, arm.urdf_path)), None)
        if spec is not None:
            sc = replace(sc, robot=spec.name)
        else:
            sc = replace(sc, urdf=arm.urdf_path)
    if sc.tip_frame is None:
        sc = replace(sc, tip_frame=arm.tip_frame)
    sc, note = fit_tip_radius(sc, arm)
    notes = [note] if note else []
    sc = fit_tip_axis(sc, spec.tip_axis if spec is not None else (1.0, 0.0, 0.0))
    home = spec.home if spec is not None else None
    n0 = np.array([0.0, 0.0, 1.0])
    bend = np.asarray(sc.nominal.bend_axis, float)
    if sc.contact_point is None:
        place = place_tip(arm, sc.tip.axis, theta_p=sc.theta_p0, distance=sc.z0, reach_x=sc.x0, normal=n0,
                          bend_axis=bend, q_seed=home)
        if place.moved:
            w, c = place.wished, place.contact_point
            notes.append(f"the tip cannot touch at ({w[0]:.3f}, {w[1]:.3f}, {w[2]:.3f}) m with theta_p0 = "
                         f"{sc.theta_p0:g} rad: the plane was put under it at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m")
        sc = replace(sc, contact_point=tuple(float(v) for v in place.contact_point))
        q_guess = place.pose.q
    else:
        q_guess = np.asarray(home, float) if home is not None else None
    if sc.q0 is None:
        surf = sc.surface()
        n, a = surf.n, sc.surface_tilt
        c = np.asarray(sc.contact_point, float)
        u_star = -math.cos(sc.theta_p0) * n0 - math.sin(sc.theta_p0) * np.cross(bend, n0)
        target = c + (sc.surface_height + sc.z0 / math.cos(a)) * n0
        pose = solve_contact_pose(arm, sc.tip.axis, theta_p=sc.theta_p0, normal=n, bend_axis=bend,
                                  plane_point=surf.s0, height=sc.z0, target=target, q_seed=q_guess, u_star=u_star)
        if not pose.converged:
            raise IKError(f"the tip of {arm.tip_frame!r} cannot start at distance z0 = {sc.z0:g} m from the plane "
                          f"(height {sc.surface_height:g} m, tilt {a:g} rad) with theta_p0 = {sc.theta_p0:g} rad; "
                          "choose a smaller --surface-tilt or another --theta0")
        if pose.target_error > 1e-4:
            notes.append(f"the start is {pose.target_error * 1e3:.1f} mm from the point above the contact")
        sc = replace(sc, q0=tuple(float(v) for v in pose.q))
    g = sc.gains
    if g.kv is None or g.ki_n is None or g.ki_t is None or g.kp_n is None or g.kp_t is None:
        try:
            rep = model_gains(arm, np.asarray(sc.q0), young_modulus=sc.nominal.young_modulus, f_d=sc.setpoints.f_n,
                              theta_p=sc.theta_p0, control_period=sc.control_period)
        except (ValueError, np.linalg.LinAlgError) as e:
            raise SofttipError(f"cannot derive gains from the model at q0 ({e}); give --kv, --kp and --ki") from None
        m = rep.gains
        sc = replace(sc, gains=replace(g, **{f: getattr(m, f) for f in ("kv", "kp_n", "ki_n", "kp_t", "ki_t")
                                             if getattr(g, f) is None}))
        notes.append("gains from the model: " + rep.describe())
    return sc, arm, notes


_ROBOT_FIELDS = ("robot", "urdf", "tip_frame", "tip_axis", "axes_turned_to", "contact_point", "q0")


def _flat(d: dict, head: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{head}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


_BASE_FLAT: dict = {}


def changed_parameters(base, scenario) -> list[str]:
    """``key=value`` for every parameter of ``scenario`` that differs from ``base`` (robot fields aside).

    Args:
        base: The named scenario it started from.
        scenario: The scenario as run (before :func:`prepare` fills in what it chooses).

    """
    cached = _BASE_FLAT.get(id(base))
    if cached is None or cached[0] is not base:  # the named scenarios are constants: flattened once each
        cached = _BASE_FLAT[id(base)] = (base, _flat(base.as_dict()))
    a, b = cached[1], _flat(scenario.as_dict())
    out = []
    for key, val in b.items():
        if key.split(".")[0] in _ROBOT_FIELDS or key in ("tip.axis", "nominal.axis") or a.get(key) == val:
            continue
        out.append(f"{key}={val:.4g}" if isinstance(val, float) else f"{key}={val}")
    return out


def robot_label(scenario) -> str:
    """The robot's name for titles and folders: the ``robot`` field, or the URDF file's stem."""
    from pathlib import Path

    return scenario.robot if scenario.urdf is None else Path(scenario.urdf).stem
