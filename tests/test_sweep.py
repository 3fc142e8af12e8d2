"""Sweeps: all cores, resumable after an interruption, the Dask backend, failing cells recorded."""

import json

import pytest

from softtip_pin.scenario import PAPER
from softtip_pin.sweep import Job, grid_values, read_results, run_jobs, stability_map_jobs


def _jobs():
    return stability_map_jobs(PAPER.with_(duration=0.3), [0.0, 1.0], [1.0], integrator="heun")


def test_grid_values():
    assert grid_values("0:1:3", "x") == [0.0, 0.5, 1.0]
    assert grid_values("1,2", "x") == [1.0, 2.0]
    assert grid_values("log:0.1:10:3", "x") == pytest.approx([0.1, 1.0, 10.0])


def test_resume_after_torn_line(tmp_path):
    path = tmp_path / "results.jsonl"
    rows = run_jobs(_jobs(), path, processes=1)
    assert [r["label"] for r in rows] == [j.label for j in _jobs()]
    # an interruption while writing the second line leaves a torn line: it is skipped and re-run
    lines = path.read_text().splitlines()
    path.write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])
    assert len(read_results(path)) == 1
    again = run_jobs(_jobs(), path, processes=1)
    assert len(again) == 2 and {r["label"] for r in again} == {j.label for j in _jobs()}


def test_parallel_equals_serial(tmp_path):
    serial = run_jobs(_jobs(), tmp_path / "a.jsonl", processes=1)
    parallel = run_jobs(_jobs(), tmp_path / "b.jsonl", processes=2)
    strip = [{k: v for k, v in r.items() if k not in ("real_time_factor",)} for r in serial]
    assert strip == [{k: v for k, v in r.items() if k not in ("real_time_factor",)} for r in parallel]


def test_failing_cell_is_a_result(tmp_path):
    # (an x0 out of reach is no longer a failure: the plane goes under the tip, docs/robots.md)
    bad = Job("missing robot", PAPER.with_(urdf=str(tmp_path / "missing.urdf"), duration=0.1), "mifrenn", "heun")
    rows = run_jobs([bad], tmp_path / "r.jsonl", processes=1)
    assert rows[0]["converged"] is False and "missing.urdf" in rows[0]["message"]
    json.dumps(rows)


@pytest.mark.slow
def test_dask_backend(tmp_path):
    pytest.importorskip("dask.distributed", reason="pip install 'softtip-pin[dask]'")
    rows = run_jobs(_jobs(), tmp_path / "d.jsonl", backend="dask", processes=2)
    serial = run_jobs(_jobs(), tmp_path / "s.jsonl", processes=1)
    assert [r["final_e_n"] for r in rows] == [r["final_e_n"] for r in serial]
