"""--tip-axis is honoured: each spelling through the CLI, recorded in the rollout, and the start pose follows it.

The check of the start pose is independent of the IK: the tip axis in the world at q0 (the tip frame's
rotation from Pinocchio times the recorded axis) must make the angle theta_p0 with the downward normal,
bent about the scenario's bend axis, and the tip centre must be z0 above the plane.
"""

import math

import numpy as np
import pytest
from planar_urdf import planar_urdf

import softtip_pin as st
from softtip_pin.cli import main
from softtip_pin.sim.scenario import PAPER, run_scenario


def _start_axis_ok(r: st.Rollout, axis) -> None:
    """The recorded axis is ``axis``, and at q0 it points at theta_p0 from -n (tip centre at z0)."""
    sc = r.meta["scenario"]
    np.testing.assert_allclose(r.meta["tip"]["axis"], axis, atol=1e-12)
    np.testing.assert_allclose(sc["tip_axis"], axis, atol=1e-12)
    arm = st.load_arm(r.meta["urdf"], tip_frame=r.meta["tip_frame"])
    u = arm.tip_rotation(r.q[0]) @ np.asarray(axis, float)  # the tip axis in the world at the start
    n, b, th = np.array([0.0, 0.0, 1.0]), np.array(sc["nominal"]["bend_axis"], float), sc["theta_p0"]
    u_star = -math.cos(th) * n - math.sin(th) * np.cross(b, n)
    np.testing.assert_allclose(u, u_star, atol=1e-6)
    height = float(arm.tip_position(r.q[0])[2] - sc["surface_height"])
    assert height == pytest.approx(sc["z0"], abs=1e-6)


@pytest.mark.parametrize("spelling,axis", [("z", (0, 0, 1)), ("-z", (0, 0, -1)), ("0 0 1", (0, 0, 1)),
                                           ("x", (1, 0, 0)), ("-1,0,0", (-1, 0, 0))])
def test_ur5_tip_axis_each_spelling(spelling, axis, tmp_path, capsys):
    # "--tip-axis -z" as two words: argparse used to take "-z" for an option ("expected one argument")
    assert main(["run", "--robot", "ur5", "--tip-axis", spelling, "--duration", "0.02", "--no-html",
                 "--out", str(tmp_path)]) == 0
    r = st.Rollout.load(tmp_path / "rollout.npz")
    _start_axis_ok(r, axis)
    head = capsys.readouterr().out.splitlines()[0]
    assert f"tip axis ({' '.join(f'{c:g}' for c in axis)})" in head  # the header says the axis it ran with


def test_ur5_start_pose_follows_the_axis():
    q = {a: np.array(PAPER.with_(robot="ur5", tip_axis=a).prepared()[0].q0) for a in ((0, 0, 1), (1, 0, 0))}
    assert np.max(np.abs(q[(0, 0, 1)] - q[(1, 0, 0)])) > 0.1  # it used to be the x pose for both


@pytest.fixture(scope="module")
def z_arm(tmp_path_factory):
    """A planar 4-link URDF whose tip frame is turned so that its z axis runs along the last link."""
    text = planar_urdf([0.32, 0.26, 0.18, 0.12], name="z_arm", tip="TOOL")
    text = text.replace('<child link="TOOL"/><origin xyz="0.12 0 0"/>',
                        '<child link="TOOL"/><origin xyz="0.12 0 0" rpy="0 1.5707963267948966 0"/>')
    assert 'rpy="0 1.5707963267948966 0"/></joint>' in text
    path = tmp_path_factory.mktemp("z_arm") / "z_arm.urdf"
    path.write_text(text)
    return path


def test_urdf_tip_axis_z_recorded(z_arm, tmp_path):
    # the issue: "--urdf … --tip-axis z records tip.axis = [1, 0, 0] in the rollout's meta"
    assert main(["run", "--urdf", str(z_arm), "--tip-frame", "TOOL", "--tip-axis", "z", "--duration", "0.3",
                 "--no-html", "--out", str(tmp_path)]) == 0
    r = st.Rollout.load(tmp_path / "rollout.npz")
    _start_axis_ok(r, (0, 0, 1))
    assert r.f_n.max() > 0.1  # and it presses along that axis


def test_python_tip_axis_and_fitting_twice(z_arm):
    # tip_axis= from Python, and a scenario fitted twice (softtip run prepares, then run_scenario again)
    from softtip_pin.sim.prepare import fit_tip_axis

    sc = PAPER.with_(urdf=str(z_arm), tip_frame="TOOL", tip_axis=(0.0, 0.0, 1.0))
    r = run_scenario(sc, "oracle", duration=0.02)
    _start_axis_ok(r, (0, 0, 1))
    fitted = sc.prepared()[0]
    again = fit_tip_axis(fitted)
    assert again.tip.axis == fitted.tip.axis and again.nominal.axis == fitted.nominal.axis
    # a fitted scenario re-fitted to another axis turns from the scenario's own x-convention, not twice
    other = fit_tip_axis(fit_tip_axis(PAPER.with_(tip_axis=(0.0, 1.0, 0.0))).with_(tip_axis=(0.0, 0.0, -1.0)))
    np.testing.assert_allclose(other.tip.axis, (0, 0, -1), atol=1e-15)
    tilted = PAPER.with_(**{"tip.axis": (math.cos(0.1), 0.0, math.sin(0.1))}, tip_axis=(0.0, 0.0, 1.0))
    t1 = fit_tip_axis(tilted)
    np.testing.assert_allclose(fit_tip_axis(t1.with_(tip_axis=(1.0, 0.0, 0.0))).tip.axis, tilted.tip.axis,
                               atol=1e-15)


@pytest.mark.parametrize("argv", [
    ["sweep", "--knowledge", "-1:1.5:6", "--kv", "1", "--help"],
    ["run", "--surface-height", "-1e-3", "--help"],
])
def test_values_with_a_minus_sign_parse(argv, capsys):
    with pytest.raises(SystemExit) as e:  # --help after the values: they parsed, then help exits 0
        main(argv)
    assert e.value.code == 0


def test_minus_sign_grid_and_axis_values():
    from softtip_pin.cli.main import build_parser

    p = build_parser()
    assert p.parse_args(["sweep", "--knowledge", "-1:1.5:6"]).knowledge == "-1:1.5:6"
    assert p.parse_args(["stability", "--knowledge", "-1,0,1"]).knowledge == "-1,0,1"
    assert p.parse_args(["run", "--tip-axis", "-z"]).tip_axis == "-z"
    assert p.parse_args(["run", "--tip-axis", "-1 0 0"]).tip_axis == "-1 0 0"
    assert p.parse_args(["run", "--theta0", "-.2"]).theta0 == -0.2
    assert p.parse_args(["run", "--surface-height", "-1e-3"]).surface_height == -1e-3


def test_unknown_short_option_still_refused(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "-q"])
    assert e.value.code == 2 and "unrecognized arguments: -q" in capsys.readouterr().err
