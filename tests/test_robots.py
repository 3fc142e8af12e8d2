"""Any robot through the CLI: by name, by URDF, the robot list, never-touching rollouts, convergence."""

import json
import subprocess
import sys

import pytest
from planar_urdf import planar_urdf

import softtip_pin as st
from softtip_pin.cli import main
from softtip_pin.robot.robots import robot_table
from softtip_pin.sim.scenario import PAPER, run_scenario
from softtip_pin.studies.metrics import summarize

OUTPUTS = ("rollout.npz", "summary.json", "rollout.html", "forces.png", "errors.png", "contact.png", "joints.png",
           "mifrenn.png")


@pytest.fixture(scope="module")
def my_arm(tmp_path_factory):
    """MY_ARM: a 4-DoF URDF that is not in the repository, its tip frame called TOOL."""
    path = tmp_path_factory.mktemp("my_arm") / "MY_ARM.urdf"
    path.write_text(planar_urdf([0.32, 0.26, 0.18, 0.12], masses=[0.9, 0.6, 0.4, 0.2], name="my_arm", tip="TOOL"))
    return path


def _run(argv):
    return subprocess.run([sys.executable, "-m", "softtip_pin", *argv], capture_output=True, text=True, timeout=600)


def test_robot_list_has_ur5_and_panda(capsys):
    rows = {r[0]: r for r in robot_table()}
    assert rows["ur5"][4] == "ok" and rows["ur5"][1] == "tool0" and rows["ur5"][2] == "0 0 1"
    assert rows["panda"][4] == "ok" and rows["arm3"][4] == "ok"
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "ur5" in out and "panda_hand_tcp" in out and "tip axis" in out


@pytest.mark.slow
def test_done_when_ur5_mifrenn_converges_and_writes_everything(tmp_path):
    res = _run(["run", "--controller", "mifrenn", "--robot", "ur5", "--out", str(tmp_path)])
    assert res.returncode == 0, res.stderr
    for name in OUTPUTS:
        assert (tmp_path / name).stat().st_size > 0, name
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["converged"] and s["robot"] == "ur5" and s["tip_frame"] == "tool0"
    assert s["max_e_n_tail"] < 0.02 * s["f_d"] and s["max_e_t_tail"] < 0.02 * s["f_d"]
    assert "ur5" in res.stdout and "gains from the model" in res.stdout
    assert (tmp_path / "rollout.html").stat().st_size <= 5e6


@pytest.mark.slow
def test_done_when_my_arm_urdf_converges(my_arm, tmp_path):
    res = _run(["run", "--controller", "mifrenn", "--urdf", str(my_arm), "--tip-frame", "TOOL", "--out",
                str(tmp_path)])
    assert res.returncode == 0, res.stderr
    for name in OUTPUTS:
        assert (tmp_path / name).stat().st_size > 0, name
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["converged"] and s["robot"] == "MY_ARM"
    assert s["max_e_n_tail"] < 0.02 * s["f_d"] and s["max_e_t_tail"] < 0.02 * s["f_d"]
    r = st.Rollout.load(tmp_path / "rollout.npz")
    assert r.q.shape[1] == 4 and r.meta["tip_frame"] == "TOOL"


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["arm3", "ur5", "panda", "planar2", "planar4"])
@pytest.mark.parametrize("controller", ["mifrenn", "oracle", "nominal"])
def test_default_gains_converge(robot, controller, tmp_path):
    if robot.startswith("planar"):
        lengths = [0.35, 0.3] if robot == "planar2" else [0.3, 0.25, 0.2, 0.15]
        path = tmp_path / f"{robot}.urdf"
        path.write_text(planar_urdf(lengths))
        sc = PAPER.with_(urdf=str(path), tip_frame="TIP")
    else:
        sc = PAPER.with_(robot=robot)
    s = summarize(run_scenario(sc, controller))
    assert s["converged"], s
    assert s["max_e_n_tail"] < 0.02 * s["f_d"] and s["max_e_t_tail"] < 0.02 * s["f_d"]


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur10", "xarm7", "z1", "ur3"])
def test_light_wrists_converge_with_per_joint_damping(robot):
    # one Kv from the wrist's tiny inertia left their shoulders undamped; the per-joint floor fixes it
    s = summarize(run_scenario(PAPER.with_(robot=robot), "mifrenn"))
    assert s["converged"], s
    assert s["max_e_n_tail"] < 0.02 * s["f_d"] and s["max_e_t_tail"] < 0.02 * s["f_d"]


def test_never_touching_says_so(my_arm, tmp_path):
    # gravity compensation and damping only, starting 5 mm above the plane: the tip never gets there
    res = _run(["run", "--controller", "damping", "--urdf", str(my_arm), "--tip-frame", "TOOL", "--duration", "0.3",
                "--z0", "0.02", "--no-html", "--out", str(tmp_path)])
    assert res.returncode == 1
    errors = [line for line in res.stderr.splitlines() if line.startswith("softtip: error:")]
    assert len(errors) == 1 and "never touched the surface" in errors[0] and "Traceback" not in res.stderr
    assert "n/a" in res.stdout and "NO" not in res.stdout
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["touched"] is False and s["converged"] is False
    assert s["settling_n"] is None and s["final_e_n"] is None and s["overshoot_n_pct"] is None


@pytest.mark.parametrize("argv,needle", [
    (["run", "--robot", "r2d2"], "one of arm3"),
    (["run", "--robot", "ur5", "--urdf", "x.urdf"], "one of them"),
    (["run", "--urdf", "/nonexistent/arm.urdf"], "no such URDF"),
    (["run", "--robot", "ur5", "--tip-frame", "nope"], "frame 'nope'"),
    (["run", "--robot", "ur5", "--tip-axis", "w"], "tip-axis"),
    (["run", "--scenario", "foo"], "--scenario"),
])
def test_bad_robot_arguments_one_line(argv, needle, tmp_path):
    out = tmp_path / "never_made"
    res = _run([*argv, "--duration", "0.1", "--out", str(out)])
    assert res.returncode == 2, res.stderr
    assert needle in res.stderr and "Traceback" not in res.stderr
    assert res.stderr.strip().count("\n") == 0
    assert not out.exists(), "a failed run left its output folder behind"


def test_summary_names_robot_and_changed_parameters(tmp_path, capsys):
    assert main(["run", "--robot", "ur5", "--duration", "0.3", "--young-modulus", "2e5", "--no-html", "--out",
                 str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "ur5 (6 joints), tip frame 'tool0'" in out and "tip.young_modulus=2e+05" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert sorted(s["changed"]) == ["duration=0.3", "tip.young_modulus=2e+05"]
    assert "hint:" in out and "--duration" in out  # 0.3 s is too short to converge


def test_rollout_repr_is_short():
    r = run_scenario(PAPER.with_(duration=0.05), "nominal")
    text = repr(r)
    assert len(text) < 200 and "arm3" in text and "51 samples" in text
    assert str(r) == text


def test_info_shows_continuous_joints(capsys):
    urdf = st.example_robot_urdf("double_pendulum_description", "double_pendulum_continuous.urdf")
    arm = st.load_arm(urdf, tip_frame="link2")
    assert arm.nq > arm.nv  # continuous joints carry (cos, sin)
    assert main(["info", str(urdf), "--tip-frame", "link2"]) == 0
    out = capsys.readouterr().out
    assert "continuous (no limits)" in out
    assert "[-1, +1]" not in out


def test_sweep_help_explains_every_flag():
    out = " ".join(_run(["sweep", "--help"]).stdout.split())  # the help's wrapping is the terminal's
    for needle in ("default: paper", "lever -1:1.5:6", "default normal", "default: log:0.01:10:7",
                   "default: results/stability_map", "dask.distributed", "--robot", "worker processes"):
        assert needle in out, needle




def test_view_shows_a_robots_start_pose():
    res = _run(["view", "--robot", "arm3", "--seconds", "1"])
    assert res.returncode == 0, res.stderr
    assert "http://127.0.0.1:" in res.stdout
    res = _run(["view"])
    assert res.returncode == 2 and "--robot NAME" in res.stderr and "Traceback" not in res.stderr
