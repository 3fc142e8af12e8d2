"""Summaries that say what happened: exploration reports its sliding speed, the damping baseline its errors."""

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from softtip_pin.cli import main
from softtip_pin.sim.scenario import PAPER, SCENARIOS, run_scenario
from softtip_pin.studies.metrics import summarize

DOCS = Path(__file__).resolve().parent.parent / "docs"


@pytest.fixture(scope="module")
def explore():
    return run_scenario(SCENARIOS["explore"], "mifrenn")


def test_explore_reports_the_sliding_speed(explore):
    r = explore
    s = summarize(r)
    # the contact point's travel over the last 0.5 s, by its end points (it slides along a straight line)
    tail = np.flatnonzero(r.t >= r.t[-1] - 0.5)
    travelled = np.linalg.norm(r.o5[tail[-1]] - r.o5[tail[0]]) / (r.t[tail[-1]] - r.t[tail[0]])
    assert s["slide_speed"] == pytest.approx(travelled, rel=2e-3)
    assert s["slide_speed_command"] == pytest.approx(0.02)
    assert s["slide_speed_held"] and s["converged"]
    # the tangent loop is a speed loop in the tail: no tangent force error is claimed there
    assert s["final_e_t"] is None and s["max_e_t_tail"] is None
    # a command the tip did not follow: not converged, although the normal force is settled
    wrong = copy.copy(r)
    wrong.meta = copy.deepcopy(r.meta)
    wrong.meta["scenario"]["setpoints"]["slide_speed"] = 0.04
    w = summarize(wrong)
    assert not w["slide_speed_held"] and not w["converged"] and w["settling_n"] == s["settling_n"]


def test_explore_cli_table(tmp_path, capsys):
    assert main(["run", "--scenario", "explore", "--no-html", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "sliding speed (last 0.5 s) / commanded" in out and "/ 20 mm/s" in out
    assert "converged (both errors" not in out and "settling time normal / tangent" not in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["slide_speed_held"] is True


def test_damping_cli_agrees_with_results_md(tmp_path, capsys):
    # docs/results.md's row for the damping baseline on the paper scenario
    row = next(line for line in (DOCS / "results.md").read_text().splitlines() if line.startswith("| damping |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "**no**" and cells[2] == cells[3] == "never"
    e_n, e_t = float(cells[4]), float(cells[5])
    # the CLI, on the same scenario: the same numbers, a table (not an error), exit 0 like any unconverged run
    assert main(["run", "--controller", "damping", "--no-html", "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["converged"] is False and s["settling_n"] is None  # never (inf) is written as null
    assert f"{s['final_e_n']:.1e}" == f"{e_n:.1e}" and f"{s['final_e_t']:.1e}" == f"{e_t:.1e}"
    assert s["touched"] is True and s["pressed"] is False
    assert "never touched" not in cap.err + cap.out and "--z0" not in cap.err + cap.out
    assert "rested on the surface without pressing" in cap.out
    assert re.search(r"final \|e_n\| / \|e_t\| .*\s1 N / 0\.3 N", cap.out)
    assert re.search(r"settling time normal / tangent\s+never / never", cap.out)


def test_damping_errors_are_the_setpoints():
    s = summarize(run_scenario(PAPER, "damping", duration=2.0))
    # N = 0 throughout, so the errors are the set-points: f_d = 1 N and lambda_d = 0.3 N
    assert s["final_e_n"] == pytest.approx(1.0, abs=1e-9) and s["final_e_t"] == pytest.approx(0.3, abs=1e-9)
    assert s["settling_n"] == float("inf") and not s["converged"] and s["cone_held"] is None
