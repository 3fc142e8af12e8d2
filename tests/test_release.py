"""A real version (issue 25, item 3): one version everywhere, the CHANGELOG by version, deprecations that
agree, a LICENSE in the repository, the sdist and the wheel, and the project's URLs in the metadata."""

from __future__ import annotations

import importlib
import os
import re
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest
import tomllib

import softtip_pin
from softtip_pin import _compat
from softtip_pin.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _v(s: str) -> tuple[int, ...]:
    return tuple(int(x) for x in s.split("."))


def test_one_version(capsys):
    assert softtip_pin.__version__ == PROJECT["version"]
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"softtip-pin {PROJECT['version']}"


def test_the_changelog_has_a_section_a_version_newest_first():
    heads = re.findall(r"^## (.+)$", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert heads[0] == "Unreleased"
    versions = [re.match(r"(\d+\.\d+\.\d+) — \d{4}-\d\d-\d\d$", h) for h in heads[1:]]
    assert all(versions), heads
    versions = [m.group(1) for m in versions]
    assert versions[0] == softtip_pin.__version__  # the installed version is the newest released section
    assert versions == sorted(versions, key=_v, reverse=True) and versions[-1] == "0.1.0"


def test_every_deprecation_names_the_same_release():
    assert _v(_compat.REMOVED_IN + ".0") > _v(softtip_pin.__version__)
    with pytest.warns(DeprecationWarning, match=rf"goes in softtip-pin {re.escape(_compat.REMOVED_IN)}$"):
        sys.modules.pop("softtip_pin.metrics", None)
        importlib.import_module("softtip_pin.metrics")
    said = []
    files = [ROOT / "README.md", ROOT / "CHANGELOG.md", *ROOT.glob("docs/*.md"), *ROOT.glob("softtip_pin/**/*.py")]
    for f in files:
        said += [(f.name, m) for m in re.findall(r"\bgo(?:es)? in (?:softtip-pin )?(\d+\.\d+)", f.read_text())]
    assert said and all(v == _compat.REMOVED_IN for _, v in said), said


def test_the_licence_is_in_the_repository_and_the_metadata():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License") and "2026, softtip-pin developers" in text
    assert PROJECT["license"] == "BSD-3-Clause" and PROJECT["license-files"] == ["LICENSE"]
    assert set(PROJECT["urls"]) == {"Homepage", "Documentation", "Changelog", "Issues"}


@pytest.mark.slow
def test_the_licence_ships_in_the_wheel_and_the_sdist(tmp_path):
    from test_arm_params import _pip, wheel_build_args

    env = {**os.environ, "SOFTTIP_PURE_PYTHON": "1"}
    _pip("wheel", "--no-deps", *wheel_build_args(), "-q", "-C", f"build-dir={tmp_path / 'build'}",
         "-w", str(tmp_path / "w"), str(ROOT), env=env)
    whl = next((tmp_path / "w").glob("softtip_pin-*.whl"))
    with zipfile.ZipFile(whl) as z:
        info = f"softtip_pin-{PROJECT['version']}.dist-info"
        assert z.read(f"{info}/licenses/LICENSE") == (ROOT / "LICENSE").read_bytes()
        meta = z.read(f"{info}/METADATA").decode()
    assert f"Version: {PROJECT['version']}\n" in meta and "License-Expression: BSD-3-Clause\n" in meta
    assert "License-File: LICENSE\n" in meta and "Project-URL: Homepage, https://" in meta
    # the sdist, by the build backend itself (what python -m build would call)
    import subprocess

    code = f"from scikit_build_core.build import build_sdist; print(build_sdist({str(tmp_path / 's')!r}))"
    (tmp_path / "s").mkdir()
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    name = res.stdout.strip().splitlines()[-1]
    with tarfile.open(tmp_path / "s" / name) as t:
        top = name.removesuffix(".tar.gz")
        assert t.extractfile(f"{top}/LICENSE").read() == (ROOT / "LICENSE").read_bytes()
        assert "License-Expression: BSD-3-Clause" in t.extractfile(f"{top}/PKG-INFO").read().decode()
