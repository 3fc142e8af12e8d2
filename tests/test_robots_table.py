"""docs/robots.md's table of example-robot-data's serial arms lists the arms benchmarks/robots_table.py
finds (issue 25, item 10): the list only, nothing simulated; and the docs' examples converge as written."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("robots_table", ROOT / "benchmarks" / "robots_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_table_lists_every_serial_arm_the_script_finds():
    t = _script()
    doc = (ROOT / "docs" / "robots.md").read_text()
    assert t.BEGIN in doc and t.END in doc, "run python benchmarks/robots_table.py"
    body = doc.split(t.BEGIN, 1)[1].split(t.END, 1)[0]
    listed = re.findall(r"^\| `([^`]+\.urdf)` \|", body, re.M)
    found = [r["file"] for r in t.arms()]
    assert found, "example-robot-data has no serial arm?"
    assert listed == found
    # every row says whether it loads, runs and converges, or why not
    for row in re.findall(r"^\| `[^`]+\.urdf` \|.*$", body, re.M):
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert len(cells) == 7 and cells[3] in ("yes", "**no**"), row
        assert cells[5] == "yes" or cells[6], row  # not converged: the precise reason


def test_the_classifier_on_known_shapes():
    t = _script()
    share = t._share()
    by = {r["file"]: r for r in map(t.classify, t.urdf_files())}
    if "ur_description/urdf/ur5_robot.urdf" not in by:
        pytest.skip("this example-robot-data has no UR5")
    ur5 = by["ur_description/urdf/ur5_robot.urdf"]
    assert ur5["arm"] and ur5["known"] == "ur5"
    quadrupeds = [f for f in by if f.startswith(("solo_description", "go2_description"))]
    assert quadrupeds and not any(by[f]["arm"] for f in quadrupeds)
    assert share.is_dir()


@pytest.mark.slow
def test_the_docs_by_name_examples_converge_as_written(tmp_path, monkeypatch):
    """docs/robots.md's ``softtip run --robot ...`` examples (in its "By name" block) end converged: the UR5
    touchdown ended 'converged ... NO' at the scenario's 3 s before its line named --duration 6."""
    import json
    import shlex

    from softtip_pin.cli import main

    doc = (ROOT / "docs" / "robots.md").read_text()
    block = doc.split("## By name", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    runs = [shlex.split(ln.split("#", 1)[0])[1:] for ln in block.splitlines() if ln.startswith("softtip run ")]
    assert any("touchdown" in r for r in runs), runs
    monkeypatch.chdir(tmp_path)
    for argv in runs:
        assert main([*argv, "--no-html"]) == 0, argv
    for summary in (tmp_path / "results").glob("*/summary.json"):
        assert json.loads(summary.read_text())["converged"] is True, summary
