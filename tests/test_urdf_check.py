"""Hostile and broken URDFs: one clear URDFError each, no C++ noise, no other exception."""

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import softtip_pin as st
from softtip_pin.cli import main

GOOD = st.arm_urdf_string()


def _write(tmp_path, text, name="robot.urdf"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _sub(pattern, repl, count=1):
    out, n = re.subn(pattern, repl, GOOD, count=count)
    assert n, pattern
    return out


BAD = {
    "malformed": (GOOD[:-40], "not well-formed XML"),
    "no_robot": ("<?xml version='1.0'?>\n<robot_x name='a'><link name='a'/></robot_x>\n", "expected <robot>"),
    "doctype_entity_bomb": (
        GOOD.replace("<robot ", '<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>\n<robot ', 1),
        "DOCTYPE",
    ),
    "external_entity": (
        GOOD.replace("<robot ", '<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n<robot ', 1),
        "DOCTYPE",
    ),
    "negative_mass": (_sub(r'<mass value="0.6"/>', '<mass value="-0.6"/>'), "mass -0.6 kg"),
    "zero_mass_with_inertia": (_sub(r'<mass value="0.6"/>', '<mass value="0"/>'), "mass 0 kg but a non-zero inertia"),
    "non_pd_inertia": (_sub(r'iyy="0.00456"', 'iyy="-0.1"'), "not positive semi-definite"),
    "nan_mass": (_sub(r'<mass value="0.6"/>', '<mass value="nan"/>'), "not finite"),
    "inf_origin": (_sub(r'<origin xyz="0.4 0.0 0.0"', '<origin xyz="inf 0 0"'), "non-finite"),
    "garbage_number": (_sub(r'<origin xyz="0.4 0.0 0.0"', '<origin xyz="0.4 zero 0"'), "not a list of numbers"),
    "floating_base": (_sub(r'<joint name="joint1" type="revolute">', '<joint name="joint1" type="floating">'),
                      "floating"),
    "no_actuated_joint": (re.sub(r'type="revolute"', 'type="fixed"', GOOD), "no actuated joint"),
    "cycle": (_sub(r"</robot>", '<joint name="loop" type="fixed"><parent link="tip"/><child link="base"/></joint>'
                   "</robot>"), "cycle"),
    "two_parents": (_sub(r"</robot>", '<joint name="j2b" type="fixed"><parent link="base"/>'
                         '<child link="link2"/></joint></robot>'), "two parents"),
    "unknown_link": (_sub(r'<child link="link2"/>', '<child link="nolink"/>'), "not defined"),
    "zero_axis": (_sub(r'<axis xyz="0.0 -1.0 0.0"/>', '<axis xyz="0 0 0"/>'), "zero axis"),
    "duplicate_link": (_sub(r"</robot>", '<link name="link1"/></robot>'), "defined twice"),
    "empty": ("", "not well-formed"),
    "mesh_absolute": (_sub(r'<sphere radius="0.015"/>', '<mesh filename="/dev/zero"/>'), "absolute mesh path"),
    "mesh_file_scheme": (_sub(r'<sphere radius="0.015"/>', '<mesh filename="file:///etc/passwd"/>'), "absolute"),
    "mesh_escape": (_sub(r'<sphere radius="0.015"/>', '<mesh filename="package://x/../../../etc/shadow"/>'), "'..'"),
    "mesh_http": (_sub(r'<sphere radius="0.015"/>', '<mesh filename="https://evil.example/m.stl"/>'), "scheme"),
    "mesh_bad_scale": (_sub(r'<sphere radius="0.015"/>', '<mesh filename="m.stl" scale="1 nan 1"/>'), "non-finite"),
    "binary": ("\x00\x01\x02garbage", "not well-formed"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_urdf_gets_clear_error(case, tmp_path, capfd):
    text, needle = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(st.URDFError) as info:
        st.load_arm(path)
    msg = str(info.value)
    assert str(path) in msg and needle in msg, msg
    assert isinstance(info.value, ValueError)
    out, err = capfd.readouterr()
    assert out == "" and err == "", "a parser wrote to the terminal"


@pytest.mark.parametrize("case", ["malformed", "doctype_entity_bomb", "negative_mass", "cycle"])
def test_check_urdf_cli_fails_without_traceback(case, tmp_path, capsys):
    path = _write(tmp_path, BAD[case][0])
    assert main(["check-urdf", str(path)]) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in err and err.startswith("softtip: error:") and err.count("\n") == 1


def test_missing_file():
    with pytest.raises(st.URDFError, match="file not found"):
        st.load_arm("/nonexistent/robot.urdf")


def test_too_many_joints(tmp_path):
    extra = "".join(f'<link name="x{i}"/><joint name="jx{i}" type="fixed"><parent link="tip"/><child link="x{i}"/>'
                    "</joint>" for i in range(1001))
    with pytest.raises(st.URDFError, match="more than the 1000"):
        st.load_arm(_write(tmp_path, GOOD.replace("</robot>", extra + "</robot>")))


def test_directory_is_not_a_file(tmp_path):
    with pytest.raises(st.URDFError, match="not a regular file"):
        st.load_arm(tmp_path)


def test_missing_tip_frame_lists_frames(tmp_path):
    with pytest.raises(st.FrameNotFoundError) as info:
        st.load_arm(None, tip_frame="tool")
    msg = str(info.value)
    assert "frame 'tool' not found" in msg and "link3" in msg and "tip" in msg
    assert main(["check-urdf", st.shipped_urdf_path().as_posix(), "--tip-frame", "tool"]) == 2


def test_too_large_is_refused(tmp_path, monkeypatch):
    import softtip_pin.robot.urdf_check as uc

    monkeypatch.setattr(uc, "MAX_URDF_BYTES", 1000)
    with pytest.raises(st.URDFError, match="byte limit"):
        st.load_arm(_write(tmp_path, GOOD))


def test_massless_frame_idiom_accepted(tmp_path):
    # UR's ee_link: mass 0 and inertia 0 is a frame, not a body
    text = _sub(r"</robot>", '<link name="ee"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" '
                'iyy="0" iyz="0" izz="0"/></inertial></link><joint name="ee_j" type="fixed">'
                '<parent link="tip"/><child link="ee"/></joint></robot>')
    arm = st.load_arm(_write(tmp_path, text), tip_frame="ee")
    np.testing.assert_allclose(arm.tip_position(arm.neutral()), [0.9, 0, 0])


def test_check_urdf_cli_good(capsys):
    assert main(["check-urdf", str(st.shipped_urdf_path())]) == 0
    out = capsys.readouterr().out
    assert "joint1" in out and "total mass: 1.9 kg" in out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pos=hs.integers(0, len(GOOD) - 1), junk=hs.text(max_size=12), cut=hs.booleans())
def test_fuzzed_urdf_never_escapes(tmp_path, pos, junk, cut):
    text = GOOD[:pos] + junk + ("" if cut else GOOD[pos:])
    path = _write(tmp_path, text, "fuzz.urdf")
    try:
        st.load_arm(path)
    except st.URDFError:
        pass


# --- issue 12: numbers as urdfdom reads them, physical inertias, mimic joints, memory, output ---------------
@pytest.mark.parametrize("value", ["6_0", "0x1p-1", "infinity", "0.6 ", "0,6", "1d0", "0b1", "٦"])
def test_mass_urdfdom_reads_differently_is_refused(value, tmp_path, capsys):
    """Python's float() takes these; urdfdom reads them as 0 (the robot then has no mass)."""
    p = _write(tmp_path, _sub(r'<mass value="0.6"/>', f'<mass value="{value}"/>'))
    assert main(["check-urdf", str(p)]) == 2
    out, err = capsys.readouterr()
    assert "OK" not in out and ("decimal notation" in err or "not finite" in err), err
    assert err.count("\n") == 1


def test_inertia_urdfdom_reads_differently_is_refused(tmp_path):
    with pytest.raises(st.URDFError, match="decimal notation"):
        st.load_arm(_write(tmp_path, _sub(r'iyy="0.00456"', 'iyy="4_56e-6"')))


def test_loaded_mass_is_compared_with_the_validated_one(tmp_path, monkeypatch):
    """The second line: should the validator ever read a number as urdfdom does not, the load is refused."""
    import softtip_pin.robot.urdf_check as uc

    monkeypatch.setattr(uc, "_number", float)  # a validator that reads numbers as Python does
    with pytest.raises(st.URDFError, match="Pinocchio loaded joint 'joint2' with mass 0 kg where the file reads 60 kg"):
        st.load_arm(_write(tmp_path, _sub(r'<mass value="0.6"/>', '<mass value="6_0"/>')))


def test_inertia_breaking_the_triangle_inequality_is_refused(tmp_path):
    text = re.sub(r'ixx="[^"]*"', 'ixx="0.001"', GOOD, count=1)
    text = re.sub(r'iyy="[^"]*"', 'iyy="0.001"', text, count=1)
    text = re.sub(r'izz="[^"]*"', 'izz="0.003"', text, count=1)
    text = re.sub(r'ixy="[^"]*"', 'ixy="0"', text, count=1)
    with pytest.raises(st.URDFError, match="triangle inequality"):
        st.load_arm(_write(tmp_path, text))


def test_mimic_joint_on_the_tip_chain_is_refused(tmp_path):
    text = _sub(r'(<joint name="joint2" type="revolute">)', r'\1<mimic joint="joint1" multiplier="1"/>')
    with pytest.raises(st.URDFError, match="'joint2' .* is a <mimic> joint"):
        st.load_arm(_write(tmp_path, text))


def test_mimic_joint_off_the_tip_chain_is_named(tmp_path, capsys):
    finger = ('<link name="finger"><inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" '
              'iyz="0" izz="1e-6"/></inertial></link><joint name="finger_joint" type="prismatic">'
              '<parent link="link2"/><child link="finger"/><axis xyz="0 0 1"/><limit lower="0" upper="0.01" '
              'effort="1" velocity="1"/><mimic joint="joint1"/></joint></robot>')
    p = _write(tmp_path, _sub(r"</robot>", finger))
    assert main(["check-urdf", str(p)]) == 0
    assert "'finger_joint' (copies 'joint1') are independent joints" in capsys.readouterr().out


def _chain(n: int) -> str:
    inert = '<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'
    parts = [f'<robot name="chain"><link name="l0">{inert}</link>']
    for i in range(1, n + 1):
        parts.append(f'<link name="l{i}">{inert}</link><joint name="j{i}" type="revolute"><parent link="l{i - 1}"/>'
                     f'<child link="l{i}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
                     '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
    parts.append(f'<link name="tip"/><joint name="jt" type="fixed"><parent link="l{n}"/><child link="tip"/>'
                 "</joint></robot>")
    return "".join(parts)


def test_998_joint_chain_is_refused_by_a_memory_estimate_before_allocating(tmp_path):
    """createData() would need ~24 GB (the OOM killer); the estimate refuses before Pinocchio builds anything."""
    from bounds import allocates_at_most

    p = _write(tmp_path, _chain(998))
    assert p.stat().st_size > 250_000
    with allocates_at_most(64 << 20), pytest.raises(st.URDFError, match="998 degrees of freedom.*GB"):
        st.load_arm(p)


def test_chain_within_the_memory_bound_loads(tmp_path):
    arm = st.load_arm(_write(tmp_path, _chain(40)))
    assert arm.nv == 40


def test_names_cannot_forge_lines_or_flood_the_terminal(tmp_path, capsys):
    forged = "link1&#10;OK  evil.urdf: robot 'trusted', root link 'base'&#x9b;2J&#13;"
    text = GOOD.replace('"link1"', f'"{forged}"').replace("'link1'", f"'{forged}'")
    huge = "x" * 1_000_000
    text = text.replace('<robot name="', f'<robot name="{huge}', 1)
    p = _write(tmp_path, text)
    assert main(["check-urdf", str(p)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert sum(line.startswith("OK") for line in lines) == 1
    assert "\x9b" not in out and "\r" not in out and "\\n" in out  # shown escaped, the 8-bit CSI too
    assert len(out) < 20_000


def test_error_with_a_control_character_is_one_line(tmp_path, capsys):
    p = _write(tmp_path, _sub(r"</robot>", '<link name="a&#10;b&#13;c"/><link name="a&#10;b&#13;c"/></robot>'))
    assert main(["check-urdf", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("softtip: error:") and "defined twice" in err


@pytest.mark.parametrize("kind", ["fifo", "proc"])
def test_non_regular_urdf_is_refused_before_reading(kind, tmp_path):
    import os
    import subprocess
    import sys

    if kind == "fifo":
        path = tmp_path / "robot.urdf"
        os.mkfifo(path)
    else:
        path = "/proc/self/status"
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "check-urdf", str(path)], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and "not a regular file" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


def test_proc_kmsg_does_not_hang():
    import os
    import subprocess
    import sys

    if not os.access("/proc/kmsg", os.R_OK):
        pytest.skip("/proc/kmsg is not readable here")
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "check-urdf", "/proc/kmsg"], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and "not a regular file" in res.stderr


_POINT_MASS = ('<link name="ee"><inertial><mass value="0.2"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" '
               'izz="0"/></inertial></link><joint name="ee_j" type="fixed"><parent link="tip"/><child link="ee"/>'
               '</joint></robot>')


def test_a_point_mass_is_accepted_with_a_note(tmp_path, capsys):
    """Issue 25 item 9: mass > 0 with no rotational inertia (talos' wrist_left_ft_link) is a point mass."""
    plain = st.load_arm(_write(tmp_path, GOOD, "plain.urdf"))
    arm = st.load_arm(_write(tmp_path, _sub(r"</robot>", _POINT_MASS)), tip_frame="ee")
    assert [lk.name for lk in arm.summary.point_masses] == ["ee"]
    # its gravity load is that of 0.2 kg at the tip: J_p(q)^T m g, J_p the tip's translational Jacobian
    q = np.array([0.3, -0.5, 0.8])
    extra = arm.gravity(q) - plain.gravity(q)
    np.testing.assert_allclose(extra, plain.tip_jacobian(q)[:3].T @ np.array([0.0, 0.0, 0.2 * 9.81]), atol=1e-9)
    assert main(["check-urdf", str(tmp_path / "robot.urdf"), "--tip-frame", "ee"]) == 0
    out = capsys.readouterr().out
    assert "note: links 'ee' (0.2 kg) have a mass and no rotational inertia: point masses (accepted)" in out


@pytest.mark.parametrize("inertia, why", [
    ('ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="-1e-4"', "not positive semi-definite"),
    ('ixx="1e-4" ixy="2e-4" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"', "not positive semi-definite"),  # indefinite
])
def test_a_negative_or_indefinite_inertia_stays_refused(inertia, why, tmp_path):
    text = _sub(r"</robot>", _POINT_MASS.replace('ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"', inertia))
    with pytest.raises(st.URDFError, match=why):
        st.load_arm(_write(tmp_path, text), tip_frame="ee")


def test_talos_left_arm_loads():
    """example-robot-data's talos_left_arm has two point-mass force-torque links; it loads (issue 25)."""
    from softtip_pin.robot.resources import example_robot_data_share

    p = example_robot_data_share() / "example-robot-data" / "robots" / "talos_data" / "robots" / "talos_left_arm.urdf"
    if not p.is_file():
        pytest.skip(f"this example-robot-data has no {p.name}")
    arm = st.load_arm(p, tip_frame="arm_left_7_link")
    assert arm.nv == 7 and {lk.name for lk in arm.summary.point_masses} >= {"wrist_left_ft_link"}
