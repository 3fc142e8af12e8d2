"""``softtip run``: simulate a scenario and write the rollout, its summary, figures and the Meshcat animation."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from ..exceptions import SimulationError, SimulationInterrupted
from .flags import (
    HelpFormatter,
    add_robot_flags,
    add_scenario_flags,
    check_run_flags,
    positive_int,
    scenario_from_args,
    scenario_listing,
)
from .output import RUN_OUTPUTS, clear_previous_run, folder_lock, not_ours, prepare_out, print_table, progress_printer

RUN_EPILOG = """\
what it writes to --out DIR:
  rollout.npz     t, q, v, tau, f_n, f_t, f_n_des, f_t_des, p, theta_p, contact, slip, ... (softtip_pin.Rollout.load)
  summary.json    controller, duration, settling times, overshoot, final errors, real-time factor, parameters,
                  the surface's shape, and a "contour" block after an exploration (arc, errors, shape recovered);
                  "link_contacts": the links other than the tip that touched the surface (docs/scene.md)
  rollout.html    the Meshcat animation, self-contained and offline (open it in a browser)
  forces.png errors.png contact.png joints.png mifrenn.png
  contour.png     after an exploration (--scenario contour): the surface recovered by touch over the true one

examples:
  softtip run                                   paper scenario, MiFRENN controller -> results/paper_mifrenn
  softtip run --controller oracle               the known-Jacobian best case -> results/paper_oracle
  softtip run --sensor-noise 0.01               -> results/paper_mifrenn_sensor.noise-0.01 (never over the main run)
  softtip run --young-modulus 5e4 --surface-tilt 0.3 --out results/robust   a plant the controller is not told about
  softtip run --robot ur5                       on example-robot-data's UR5 -> results/paper_ur5_mifrenn
  softtip run --robot ur5 --tip-axis -z         another tip axis (x, y, z, -x, -y, -z or "ax ay az")
  softtip run --surface sphere --surface-radius 0.08   press on a ball the controllers take for a plane
  softtip run --surface cylinder --surface-inside      inside a pipe of 5 cm (a bowl: --surface sphere)
  softtip run --scenario contour                follow an unknown cylinder by touch, recover its shape
  softtip run --urdf my_arm.urdf --tip-frame tip --tip-axis x    your own robot (docs/robots.md)
  softtip run --view                            and replay it in the browser until Ctrl-C
  softtip run --robot ur5 --scenario tilt --stop-on-link-contact   end at the first link (not the tip) touching

the default folder is named after the scenario, the robot, the controller and every parameter changed;
a folder that holds a run made with other parameters is refused unless --force.

the start pose comes from inverse kinematics (the tip touching the plane at --theta0), the plane goes
under the tip, and the gains not given come from the model (Kv from the wrist inertia, ki from the
contact stiffness); the run prints what it chose.
"""


def _summary_rows(s: dict) -> list[tuple[str, str]]:
    touched = s.get("touched", True)

    def f(x, unit="", fmt="{:.3g}"):
        if not touched and unit != "x real time" and x is None:
            return "n/a"
        if x is None or (isinstance(x, float) and not math.isfinite(x)):
            return "never" if unit == "s" else "-"
        return fmt.format(x) + (f" {unit}" if unit else "")

    def pct(x):
        return "n/a" if x is None else f(100 * x, "%")

    rows = [
        ("robot", str(s.get("robot_line", s.get("robot", "")))),
        ("controller", str(s.get("controller"))),
    ]
    if s.get("changed"):
        rows.append(("changed parameters", ", ".join(s["changed"])))
    if "normal_identified" in s:  # a plane-learning controller (docs/mifrenn.md §10)
        rows.append(("surface normal identified", "yes" if s["normal_identified"] else
                     f"NO: {s.get('normal_identified_why')} (its own errors are no evidence)"))
    if not touched:
        return rows + [
            ("converged (both errors < 2 % of f_d)", "n/a: never touched the surface"),
            ("settling / overshoot / final errors", "n/a (no contact)"),
            ("simulated / wall time", f"{f(s.get('duration'), 's')} / {f(s.get('wall_time'), 's')}"),
        ]
    c = s.get("contour")
    if c:
        if "held" in c:
            rows.append(("traverse held (RMS |e_n| <= 5 % of f_d, no lift-off, speed within 5 %)",
                         "yes" if c["held"] else "NO"))
        rows.append(("contour: arc / RMS normal error / lift-off",
                     f"{f(c.get('arc_length', 0.0) * 100, 'cm')} / {f(c.get('rms_normal_error'), 'N')} / "
                     f"{pct(c.get('lift_off_fraction'))}"))
        rms = c.get("shape_error_rms")
        rms_txt = f(rms * 1e3 if rms is not None else None, "mm")
        if c.get("fit") == "plane":  # no radius to recover: the flat fit against the true plane
            tilt, off, k = c.get("recovered_tilt"), c.get("recovered_offset"), c.get("recovered_curvature")
            rows.append(("contour: shape error RMS / fitted plane",
                         f"{rms_txt} / tilt {f(tilt * 1e3 if tilt is not None else None, 'mrad')}, height "
                         f"{f(off * 1e3 if off is not None else None, 'mm', '{:+.2g}')} against the true plane"))
            rows.append(("contour: fitted curvature",
                         f"{f(k, '/m')} (true 0: a plane)"))
        else:
            radius = c.get("recovered_radius")
            true = c.get("true_radius")
            rows.append(("contour: shape error RMS / fitted radius",
                         f"{rms_txt} / {f(radius * 1e3 if radius else None, 'mm')} "
                         f"(true {f(true * 1e3 if true else None, 'mm')})"))
    cone = ("n/a (never in contact)" if s.get("cone_held") is None else
            ("held" if s.get("cone_held") else "VIOLATED") + f", max |T|/(mu N) rolling "
            f"{f(s.get('max_cone_ratio_rolling'))}")
    wall = (f"{f(s.get('duration'), 's')} / {f(s.get('wall_time'), 's')} "
            f"({f(s.get('real_time_factor'), 'x real time')})")
    contact = f"{pct(s.get('contact_fraction'))} / {pct(s.get('slip_fraction'))} of the time"
    if s.get("slide_speed") is not None:  # tactile exploration: the tangent loop regulates a speed
        cmd = s.get("slide_speed_command")
        rel = f" ({100 * (s['slide_speed'] - cmd) / cmd:+.1f} %)" if cmd else ""
        if c and c.get("fit") != "plane":  # a traverse over a curved surface: the normal turns, nothing settles
            settle = [("converged / settling time normal",
                       "- (a traverse over a curved surface: judged by 'traverse held' above)")]
        else:
            settle = [("converged (|e_n| < 2 % of f_d, speed within 5 %)", "yes" if s.get("converged") else "NO"),
                      ("settling time normal", f(s.get("settling_n"), "s"))]
        return rows + settle + [
            ("overshoot normal", f(s.get("overshoot_n_pct"), "%")),
            ("final |e_n| (mean, last 0.5 s)", f(s.get("final_e_n"), "N")),
            ("sliding speed (last 0.5 s) / commanded",
             f"{f(s['slide_speed'] * 1e3, 'mm/s')} / {f(cmd * 1e3 if cmd else None, 'mm/s')}{rel}"),
            ("in contact / slipping", contact),
            ("Coulomb cone |T| <= mu N (whole force)", cone),
            ("simulated / wall time", wall),
        ]
    return rows + [
        ("converged (both errors < 2 % of f_d)", "yes" if s.get("converged") else "NO"),
        ("settling time normal / tangent", f"{f(s.get('settling_n'), 's')} / {f(s.get('settling_t'), 's')}"),
        ("overshoot normal / tangent", f"{f(s.get('overshoot_n_pct'), '%')} / {f(s.get('overshoot_t_pct'), '%')}"),
        ("final |e_n| / |e_t| (mean, last 0.5 s)", f"{f(s.get('final_e_n'), 'N')} / {f(s.get('final_e_t'), 'N')}"),
        ("in contact / slipping", contact),
        ("Coulomb cone |T| <= mu N (whole force)", cone),
        ("simulated / wall time", wall),
    ]


def _contour(r, arm, sc):
    """``(block, points)`` of a rollout that explored (studies.contour), or None."""
    from ..studies.contour import contour_summary, recover_contact_points, traverse_mask

    if not len(r) or not traverse_mask(r).any():
        return None
    block = contour_summary(r, arm, sc.nominal.radius, sc.nominal.young_modulus)
    points, _ = recover_contact_points(r, arm, sc.nominal.radius, sc.nominal.young_modulus,
                                       traverse_mask(r) & r.contact)
    return block, points


def _robot_line(sc, arm) -> str:
    from ..sim.prepare import robot_label

    axis = " ".join(f"{c:g}" for c in (sc.tip_axis or (1.0, 0.0, 0.0)))
    from ._table import shown

    return f"{shown(robot_label(sc), 200)} ({arm.nv} joints), tip frame '{shown(arm.tip_frame)}', tip axis ({axis})"


def _not_converged_hint(r, s) -> str | None:
    """A hint when the errors were still shrinking at the end: the duration was too short."""
    if s.get("converged") or not s.get("touched", True) or not r.success or len(r) < 20 or s.get("contour"):
        return None  # an exploration is judged by its "contour" block, not by settling
    ramp = float(r.meta.get("scenario", {}).get("setpoints", {}).get("ramp", 0.0))
    if r.duration < ramp + 1.0:
        return (f"not converged in {r.duration:g} s, which is short: the set-points ramp in over {ramp:g} s and the "
                f"force loops need a few seconds more; try --duration 5")
    err = np.maximum(np.abs(r.f_n_des - r.f_n), np.abs(r.f_t_des - r.f_t))
    n = len(err)
    late, mid = np.nanmean(err[int(0.9 * n):]), np.nanmean(err[int(0.4 * n):int(0.5 * n)])
    if late < 0.7 * mid:
        return (f"not converged in {r.duration:g} s, but the force errors were still falling ({mid:.2g} N at "
                f"mid-run, {late:.2g} N at the end): try --duration {max(2 * r.duration, 5):g}")
    return None


MAX_FOLDER_NAME = 80
"""Longest default folder name [characters]; a longer list of changes is cut and ends in a hash of it all."""


def _token(text: str) -> str:
    """``key=value`` as a shell-safe folder-name part (letters, digits, ``-``, ``_``, ``.``): ``key-value``.

    In the value a minus sign is ``m`` (``surface_tilt=-0.1`` -> ``surface_tilt-m0.1``), a list's commas are
    ``_``, an exponent's ``+`` goes (``2e+05`` -> ``2e05``); anything else outside the set is dropped.
    """
    key, sep, value = text.partition("=")
    value = re.sub(r"(?<![0-9.eE])-", "m", value.replace(", ", ",")).replace("+", "").replace(",", "_")
    out = f"{key}-{value}" if sep else key
    return re.sub(r"[^A-Za-z0-9._-]", "", out)


def _axis_token(axis) -> str:
    """A tip axis for a folder name: ``x``, ``mz`` (−z) for a unit axis, else its components."""
    a = np.asarray(axis, dtype=float)
    for i, name in enumerate("xyz"):
        if np.allclose(a, np.eye(3)[i]):
            return name
        if np.allclose(a, -np.eye(3)[i]):
            return "m" + name
    return ",".join(f"{c:.4g}" for c in a)


def run_identity(args, sc, changed: list[str]) -> dict:
    """What makes a run the run it is: scenario, robot, controller, every changed parameter and option.

    Two runs with the same identity may replace each other's folder; a run with another identity never
    replaces one silently (:func:`check_folder_run`). Written to ``summary.json`` as ``"run"``.
    """
    from ..robot.robots import ROBOTS
    from ..sim.prepare import robot_label

    spec = ROBOTS.get(sc.robot) if sc.urdf is None else None
    frame = getattr(args, "tip_frame", None)
    if frame is not None and (spec.tip_frame if spec is not None else "tip") == frame:
        frame = None  # the robot's own: the same run as without the flag
    axis = None if getattr(args, "tip_axis", None) is None else list(sc.tip_axis)
    if axis is not None and np.allclose(axis, spec.tip_axis if spec is not None else (1.0, 0.0, 0.0)):
        axis = None
    # a --urdf run must name its tip: the frame and axis are part of the robot, not changes of the scenario
    # (kept here, so that a run with another tip never replaces this one's folder silently; not in its name:
    # default_folder(..., urdf=True))
    return {"scenario": sc.name, "robot": robot_label(sc), "controller": args.controller,
            "changed": list(changed), "tip_frame": frame, "tip_axis": axis,
            "integrator": args.integrator, "seed": args.seed, "backend": args.backend,
            "log_every": args.log_every, **_link_identity(args)}


def _link_identity(args) -> dict:
    """The link check's part of a run's identity: only when it changes the rollout (an older run matches)."""
    return {"stop_on_link_contact": True} if getattr(args, "stop_on_link_contact", False) else {}


def default_folder(identity: dict, unseeded_changes: list[str], urdf: bool = False) -> str:
    """``results/<scenario>[_<robot>]_<controller>[_<change>...]``: a changed run gets a folder of its own.

    ``softtip run`` writes ``results/paper_mifrenn``; ``softtip run --sensor-noise 0.01`` writes
    ``results/paper_mifrenn_sensor.noise-0.01``, so it never replaces the main job's results. A name is
    shell-safe (letters, digits, ``-``, ``_``, ``.``: :func:`_token`); one longer than
    :data:`MAX_FOLDER_NAME` is cut and ends in a hash of every change (``summary.json``'s ``"run"`` keeps
    the whole list). A ``--urdf`` run's tip frame and axis are its robot's, not changes: not in the name.
    """
    import hashlib

    head = f"{identity['scenario']}_{identity['controller']}" if identity["robot"] == "arm3" else \
        f"{identity['scenario']}_{identity['robot']}_{identity['controller']}"
    parts = [_token(c) for c in unseeded_changes]
    if identity["tip_frame"] is not None and not urdf:
        parts.append(_token(f"tip_frame={identity['tip_frame']}"))
    if identity["tip_axis"] is not None and not urdf:
        parts.append(_token("tip_axis=" + _axis_token(identity["tip_axis"])))
    for key, default in (("integrator", "heun"), ("seed", None), ("backend", None), ("log_every", 1),
                         ("stop_on_link_contact", None)):
        if identity.get(key) != default:
            parts.append(_token(f"{key}={identity[key]}"))
    name = "_".join([_token(head), *parts])
    if len(name) > MAX_FOLDER_NAME:
        digest = hashlib.sha256(name.encode()).hexdigest()[:10]
        name = name[: MAX_FOLDER_NAME - 11].rstrip("_") + "_" + digest
    return f"results/{name}"


def _describe(identity: dict) -> str:
    changed = ", ".join(identity.get("changed") or []) or "none"
    return f"{identity.get('scenario')} scenario, {identity.get('robot')}, {identity.get('controller')} controller, " \
           f"changed: {changed}"


def _stored_identity(summary: dict) -> dict:
    """The identity of the run a summary.json describes (older summaries: from the fields they have)."""
    if isinstance(summary.get("run"), dict):
        return summary["run"]
    # (their tip axis and frame are the fitted ones, whether asked for or not: not compared)
    return {"scenario": summary.get("scenario"), "robot": summary.get("robot"), "controller": summary.get("controller"),
            "changed": summary.get("changed") or [], "tip_frame": None, "tip_axis": None,
            "integrator": summary.get("integrator"), "seed": summary.get("seed"), "backend": None, "log_every": 1}


def check_folder_run(out: Path, identity: dict, force: bool) -> None:
    """Refuse to replace a run made with other parameters in ``out`` unless ``--force``.

    The same run again (same identity) replaces its own results: that is how a result is refreshed.
    """
    from ..exceptions import SofttipError

    if force:
        return
    summary = _read_summary(out)
    if summary is None:
        return  # no summary softtip can read: nothing identifies a run to protect (check_foreign_files decides)
    stored = _stored_identity(summary)
    if all(stored.get(k) == identity.get(k) for k in set(identity) | set(stored)):
        return
    raise SofttipError(f"{out} holds a run with other parameters ({_describe(stored)}); this run is "
                       f"{_describe(identity)}. Choose another --out, leave --out out to get a folder named after "
                       "what changed, or add --force to replace it")


def _cmd_run(args: argparse.Namespace) -> int:
    from ..sim.prepare import changed_parameters, robot_label
    from ..sim.scenario import SCENARIOS, run_scenario
    from ..studies.metrics import summarize

    check_run_flags(args)
    sc = scenario_from_args(args)  # bad flags end here, before any folder is made
    base = SCENARIOS[args.scenario]
    changed = changed_parameters(base, sc)
    # the folder names the seed, not the start it perturbed
    unseeded = changed if args.seed is None else changed_parameters(base, scenario_from_args(
        argparse.Namespace(**{**vars(args), "seed": None})))
    if sc.surface_shape in ("mesh", "heightmap"):
        sc.surface()  # the file checked and loaded (its references, size, numbers) before anything is written
    sc, arm, notes = sc.prepared()  # robot, IK start pose, gains: these can fail too
    if not args.no_html or args.view:  # every mesh the page would draw, checked before anything is written
        from ..robot.mesh_paths import check_viewer_meshes

        check_viewer_meshes(arm)
    check = _link_check(args, sc, arm)  # the links' collision geometry: its meshes checked before anything is written
    robot = robot_label(sc)
    identity = run_identity(args, sc, changed)
    out = prepare_out(args.out or default_folder(identity, unseeded, urdf=sc.urdf is not None))
    with folder_lock(out):
        check_folder_run(out, identity, args.force)
        check_foreign_files(out, args)
        record = clear_previous_run(out)
        return _run_into(args, sc, arm, notes, changed, robot, out, run_scenario, summarize, identity, record,
                         check)


def _link_check(args, sc, arm):
    """The check of every link against the surface (docs/scene.md), or None with --no-link-check."""
    if getattr(args, "no_link_check", False):
        return None
    from ..exceptions import URDFError
    from ..physics.link_contacts import LinkCheck

    try:
        return LinkCheck(arm, sc.surface())
    except URDFError as e:
        raise URDFError(e.path, f"{e.fault.rstrip('.')} (read for the links' check against the surface); or run "
                        "with --no-link-check") from e


def _link_lines(events, check, stopped: bool) -> list[str]:
    """One line per link that touched the surface (or one saying none did)."""
    if check is None:
        return []
    if not events:
        return [f"link contacts: none (checked {len(check.link_names)} links every control period; the tip "
                f"({', '.join(check.geometry.tip_links) or '-'}) and the mount excluded)"]
    lines = [f"link contact: '{e['link']}' touched the surface at t = {e['t_first']:.4f} s, "
             f"{e['max_depth'] * 1e3:.3g} mm deep at most" for e in events]
    if stopped:
        lines[-1] += " (the run stopped there: --stop-on-link-contact)"
    return lines


def _summary_schema():
    """The fields of a summary.json that identify its run (the rest: bounded only)."""
    from .._validate import Int, List, Nullable, Obj, OneOf, Str, Vec

    text = Nullable(Str(1000))
    changed = Nullable(List(Str(1000), 1000))
    run = Obj({"scenario": text, "robot": text, "controller": text, "changed": changed, "tip_frame": text,
               "tip_axis": Nullable(Vec(3)), "integrator": text, "seed": Nullable(Int()), "backend": text,
               "log_every": Nullable(Int(1))})
    return Obj({"run": run, "scenario": text, "robot": text, "controller": text, "changed": changed,
                "integrator": text, "seed": Nullable(OneOf((Int(), Str(100))))})


def _read_summary(out: Path) -> dict | None:
    """The folder's summary.json read whole (bounded, checked); None when absent or not a softtip summary."""
    import os

    from .output import MAX_SUMMARY_BYTES, read_json_file

    if not os.path.lexists(out / "summary.json"):
        return None
    summary, _ = read_json_file(out / "summary.json", MAX_SUMMARY_BYTES, _summary_schema(), "a summary.json")
    return summary


def _is_softtip_run(out: Path) -> bool:
    """A folder a softtip before the manifest wrote: its summary.json is a softtip summary."""
    s = _read_summary(out)
    return s is not None and isinstance(s.get("controller"), str) and ("run" in s or "scenario" in s)


def check_foreign_files(out: Path, args) -> None:
    """Refuse to overwrite files softtip did not write (a user's summary.json, figures) unless ``--force``.

    Files the folder's manifest records as softtip's are replaced as usual, and so are those of a folder an
    older softtip wrote (no manifest, a softtip summary.json): that is how a run is refreshed.
    """
    from softtip_viz.figures import FIGURES

    from ..exceptions import SofttipError
    from .output import MANIFEST, OutputRecord

    record = OutputRecord(out)
    no_manifest = not (out / MANIFEST).exists() and not (out / MANIFEST).is_symlink() and _is_softtip_run(out)
    names = [n for n in (*RUN_OUTPUTS, *FIGURES) if not (n == "rollout.html" and args.no_html)]
    foreign = [n for n in names if (out / n).exists() or (out / n).is_symlink()]
    foreign = [n for n in foreign if not record.replaceable(n)]
    if foreign and not no_manifest and not args.force:
        from ._table import shown

        why = f" (its {MANIFEST} is damaged: {shown(record.fault, 120)})" if record.fault else ""
        raise SofttipError(f"{out} holds files softtip did not write ({shown(', '.join(foreign), 200)}){why}; this "
                           "run would replace them. Choose another --out, or add --force to replace them")


def _run_into(args, sc, arm, notes, changed, robot, out: Path, run_scenario, summarize, identity, record,
              check=None) -> int:
    from ._signals import acknowledge

    print(f"softtip run: {sc.name} scenario on {_robot_line(sc, arm)}, {args.controller} controller, "
          f"{sc.duration:g} s at dt = {sc.dt:g} s ({args.integrator}), control at {1 / sc.control_period:g} Hz",
          flush=True)
    if sc.surface_shape in ("mesh", "heightmap"):
        d = sc.surface().describe()
        print(f"  the surface: a {'mesh' if d['kind'] == 'mesh' else 'height map'} of {d['triangles']} triangles "
              f"from {d['file']} (hash {d['content_hash']}; the controllers are not told)", flush=True)
    elif sc.surface_shape != "plane":
        what = {"sphere": ("sphere", "bowl"), "cylinder": ("cylinder", "pipe")}[sc.surface_shape][sc.surface_inside]
        print(f"  the surface: a {what} of radius {sc.surface_radius:g} m (the controllers are not told)", flush=True)
    for note in notes:
        print(f"  {note}", flush=True)
    failed = None
    stop = bool(getattr(args, "stop_on_link_contact", False)) and check is not None
    if stop:
        from ..sim.link_watch import run_scenario_watched as run_scenario  # chunked, ends at the first contact
    try:
        r = run_scenario(sc, args.controller, arm=arm, progress=progress_printer("simulating"),
                         raise_on_error=True, integrator=args.integrator, backend=args.backend,
                         log_every=args.log_every, **({"stop": True} if stop else {}))
    except SimulationError as e:  # a diverged or interrupted rollout: save what there is
        failed = e
        r = e.rollout
        if isinstance(e, SimulationInterrupted):
            acknowledge()  # the signal is acted on: the partial results are saved, then exit 130/143
    r.meta["changed"] = changed
    r.meta["notes"] = notes
    if check is not None and "link_contacts" not in r.meta:
        from ..sim.link_watch import rollout_link_contacts

        r.meta["link_contacts"] = rollout_link_contacts(r, arm, check=check)
    s = summarize(r)
    if check is not None:
        s["link_contacts"] = r.meta["link_contacts"]
    s.update(controller=args.controller, scenario=sc.name, wall_time=r.meta.get("wall_time"),
             surface=sc.surface().describe(),
             parameters=sc.as_dict(), seed=args.seed, integrator=args.integrator, robot=robot,
             tip_frame=arm.tip_frame, robot_line=_robot_line(sc, arm), changed=changed, notes=notes, run=identity)
    if failed is not None:
        s["real_time_factor"] = None
    contour = _contour(r, arm, sc)
    if contour is not None:
        s["contour"] = contour[0]
        s["judged_by"] = "contour.held"  # a traverse: its own criterion (studies.contour)
        if contour[0].get("fit") != "plane":  # the normal turns along the path: nothing is meant to settle
            s.update(converged=None, settling_n=None, settling_t=None, settling=None)
    with record.recording():  # each file entered in the manifest, with its hash, before it appears
        return _write_results(args, sc, r, s, out, record, contour, failed, check)


def _write_results(args, sc, r, s, out: Path, record, contour, failed, check) -> int:
    from ._signals import was_terminated

    paths = [record.add(r.save(out / "rollout.npz"))]
    from .._io import atomic_write_text
    from ..sim.rollout import _jsonable

    paths.append(record.add(atomic_write_text(out / "summary.json", json.dumps(
        {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in s.items()},
        indent=2, default=_jsonable) + "\n")))
    import softtip_viz as sv

    paths += [record.add(p) for p in sv.plot_rollout(r, out)]
    if contour is not None:
        paths.append(record.add(sv.plot_contour(r, contour[1], contour[0], out / "contour.png")))
    if not args.no_html:
        paths.append(record.add(sv.export_html(r, out / "rollout.html")))
    print()
    print_table(_summary_rows(s))
    for line in _link_lines(s.get("link_contacts"), check, r.message.startswith("stopped at")):
        print(line)
    print("\nwrote:")
    for p in paths:
        print(f"  {p}")
    left = not_ours(out, (*RUN_OUTPUTS, *sv.FIGURES), paths)
    if left:
        print(f"note: {', '.join(left)} in {out} were not written by this run (an earlier run's, or yours): left "
              "as they are")
    if failed is not None:
        print(f"softtip: error: the rollout stopped early: {failed} (the partial rollout and its figures "
              "were written)", file=sys.stderr)
        if isinstance(failed, SimulationInterrupted):
            return 143 if was_terminated() else 130
        return 1
    if r.message.startswith("stopped at"):  # --stop-on-link-contact: the run did what was asked
        print(f"{r.message}; the partial rollout and its figures were written")
        if args.view:
            sv.serve(r)
        return 0
    if not s.get("touched", True):
        gap = float(np.nanmin(-r.p)) * 1e3 if len(r) else float("nan")  # [mm]
        why = ("the damping controller applies no force to reach it" if args.controller == "damping"
               else "the force loop kept it off")
        print(f"softtip: error: the tip never touched the surface (it came no closer than {gap:.3g} mm; {why}): "
              "the metrics are n/a; try another --controller, a smaller --z0, or a --surface-height nearer the tip",
              file=sys.stderr)
        return 1
    if not s.get("pressed", True):
        why = "the damping controller applies no force" if args.controller == "damping" else "nothing pushed it in"
        print(f"note: the tip rested on the surface without pressing into it (N = 0 throughout; {why}): the force "
              f"errors are the set-points themselves")
    hint = _not_converged_hint(r, s)
    if hint:
        print(f"hint: {hint}")
    if args.view:
        sv.serve(r)
    return 0


def add_command(sub) -> None:
    """Register ``softtip run``."""
    p = sub.add_parser("run", help="simulate a scenario and write rollout, summary, figures, animation",
                       description="Simulate the paper scenario (or another) under a force controller, then "
                       "write the rollout, a summary, figures and a Meshcat animation. Never blocks unless --view.",
                       epilog=scenario_listing() + RUN_EPILOG, formatter_class=HelpFormatter)
    add_scenario_flags(p)
    add_robot_flags(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<scenario>_<controller>, "
                   "results/<scenario>_<robot>_<controller> for another robot, followed by what changed: "
                   "results/paper_mifrenn_sensor.noise-0.01)")
    p.add_argument("--force", action="store_true", help="replace a run made with other parameters in --out "
                   "(without it, such a folder is refused; the same run again always replaces its own)")
    p.add_argument("--view", action="store_true", help="then replay in the browser (live server) until Ctrl-C")
    p.add_argument("--no-html", action="store_true", help="skip the Meshcat animation (faster)")
    p.add_argument("--backend", choices=("kernel", "python"), default=None,
                   help="the compiled kernel (default when installed) or the pure-Python reference loop")
    p.add_argument("--stop-on-link-contact", action="store_true", help="end the run at the first control period "
                   "where a link other than the tip touches the surface (docs/scene.md)")
    p.add_argument("--no-link-check", action="store_true", help="do not check the links against the surface "
                   "(summary.json then has no link_contacts)")
    p.add_argument("--log-every", type=positive_int, default=1, metavar="N",
                   help="keep every N-th sample in the rollout (long runs: less memory; default 1)")
    p.set_defaults(func=_cmd_run)
