"""The shipped URDF is what the generator writes; variants and bad parameters."""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.cli import main


def test_committed_urdf_equals_generator():
    assert st.shipped_urdf_path().read_text() == st.arm_urdf_string(st.DEFAULT_ARM)


def test_variant_via_cli(tmp_path, capsys):
    out = tmp_path / "my_arm.urdf"
    assert main(["urdf", "--l1", "0.5", "--m3", "0.4", "--tip-radius", "0.02", "--out", str(out)]) == 0
    arm = st.load_arm(out)
    np.testing.assert_allclose(arm.tip_position(arm.neutral()), [1.0, 0, 0])
    assert math.isclose(arm.total_mass, 1.0 + 0.6 + 0.4)


@pytest.mark.parametrize("field,value", [("l1", -0.1), ("m2", 0.0), ("tip_radius", float("nan")),
                                          ("link_radius", 5.0)])
def test_bad_params_raise_with_range(field, value):
    with pytest.raises(st.ParameterError) as info:
        st.ArmParams(**{field: value})
    assert field in str(info.value) and "expected" in str(info.value)


def test_cli_bad_param_exit_code(tmp_path, capsys):
    assert main(["urdf", "--l1", "-1", "--out", str(tmp_path / "x.urdf")]) == 2
    assert "l1" in capsys.readouterr().err
    assert not (tmp_path / "x.urdf").exists()


def test_unwritable_out(tmp_path, capsys):
    assert main(["urdf", "--out", str(tmp_path / "missing" / "x.urdf")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_info_cli(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "joint3" in out and "1.9 kg" in out


def test_import_does_not_load_viz():
    code = ("import sys, softtip_pin; "
            "print(any(m.startswith(('softtip_viz','meshcat','matplotlib')) for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def _pip(*args, env=None) -> None:
    """Run pip; on failure the test fails with pip's own message (its last 3000 characters), not a bare exit code."""
    res = subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True, env=env)
    if res.returncode != 0:
        pytest.fail(f"pip {' '.join(args)} failed ({res.returncode}):\n{(res.stdout + res.stderr)[-3000:]}",
                    pytrace=False)


def wheel_build_args() -> list[str]:
    """How this test builds its wheel: without build isolation when the build tools are here, else with it.

    The ``test`` extra installs scikit-build-core, the build backend; CMake (and make or ninja) come from the
    system (``apt-get install cmake``) or from PyPI's ``cmake`` package. Missing them, pip builds in an isolated
    environment and fetches them itself, as ``pip install .`` did (slower: it installs libpinocchio there too).
    """
    import importlib.util
    import shutil

    tools = importlib.util.find_spec("scikit_build_core") is not None
    cmake = shutil.which("cmake") or importlib.util.find_spec("cmake") is not None
    generator = shutil.which("make") or shutil.which("ninja") or importlib.util.find_spec("ninja") is not None
    return ["--no-build-isolation"] if tools and cmake and generator else []


@pytest.mark.slow
def test_shipped_urdf_from_wheel(tmp_path):
    """Build a wheel, install it (not editable) into a folder, find the URDF from outside the checkout."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    wheels = tmp_path / "wheels"
    # the pure-Python wheel: this test is about the URDF resource, not the compiled kernel (test_build.py);
    # built in a folder of its own, so the checkout's build/ (reused by pip install .) is left alone
    _pip("wheel", "--no-deps", *wheel_build_args(), "-q", "-C", f"build-dir={tmp_path / 'build'}",
         "-w", str(wheels), repo, env={**os.environ, "SOFTTIP_PURE_PYTHON": "1"})
    whl = next(wheels.glob("softtip_pin-*.whl"))
    site = tmp_path / "site"
    _pip("install", "--no-deps", "-q", "--target", str(site), str(whl))
    code = textwrap.dedent("""
        import sys  # an editable checkout's import hook (scikit-build-core) would shadow the installed copy
        sys.meta_path[:] = [f for f in sys.meta_path if type(f).__name__ != "ScikitBuildRedirectingFinder"]
        import softtip_pin, softtip_viz
        arm = softtip_pin.load_arm()
        # built without the kernel: it says so, and simulate runs on the Python backend
        from softtip_pin.sim import kernel
        assert not kernel.available() and "not installed" in kernel.unavailable_reason()
        r = softtip_pin.simulate(arm, softtip_pin.SoftTip(), softtip_pin.Surface(), softtip_pin.zero_torque,
                                 softtip_pin.planar_ik(0.55, 0.1, -1.9), duration=0.01)
        assert r.meta["backend"] == "python"
        print(softtip_pin.__file__)
        print(arm.urdf_path)
    """)
    # the installed copy comes first on the path; the dependencies come from this environment
    env = {**os.environ, "PYTHONPATH": str(site)}
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    module, urdf = res.stdout.split()
    assert module.startswith(str(site)) and urdf.startswith(str(site)), res.stdout
