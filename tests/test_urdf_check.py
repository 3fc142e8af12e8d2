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
    "non_pd_inertia": (_sub(r'iyy="0.00456"', 'iyy="-0.1"'), "not positive definite"),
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
    import softtip_pin.urdf_check as uc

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
