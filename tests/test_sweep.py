"""Sweeps: all cores, resumable after an interruption, the Dask backend, failing cells recorded."""

import json
import time

import pytest

from softtip_pin.exceptions import SofttipError
from softtip_pin.sim.scenario import PAPER
from softtip_pin.studies.sweep import Job, grid_values, read_results, run_jobs, stability_map_jobs

psutil = pytest.importorskip("psutil")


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


@pytest.mark.parametrize("backend", ["threads", "processes"])
def test_threads_equal_processes(tmp_path, backend):
    rows = run_jobs(_jobs(), tmp_path / "t.jsonl", processes=2, backend=backend)
    ref = run_jobs(_jobs(), tmp_path / "s.jsonl", processes=1, backend="processes")
    strip = [{k: v for k, v in r.items() if k not in ("real_time_factor",)} for r in ref]
    assert strip == [{k: v for k, v in r.items() if k not in ("real_time_factor",)} for r in rows]


def test_python_controller_is_refused_on_threads(tmp_path):
    from softtip_pin.exceptions import ParameterError
    from softtip_pin.studies.sweep import _threads_cannot_run

    job = Job("own", PAPER.with_(duration=0.1), "mine", "heun")
    assert "built-in" in _threads_cannot_run([(job, None)])
    with pytest.raises(ParameterError, match="processes"):
        run_jobs([job], tmp_path / "r.jsonl", backend="threads")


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


# --- issue 12: a cell is all of its parameters; one sweep per file; damaged lines; workers die with us -----
def test_folder_made_with_other_parameters_is_refused(tmp_path):
    from softtip_pin.studies.sweep import StaleResultsError

    path = tmp_path / "results.jsonl"
    run_jobs(_jobs(), path, processes=1)
    for change in ({"duration": 0.2}, {"gains.ki_n": 0.0}, {"tip.law": "energy"}):
        other = stability_map_jobs(PAPER.with_(duration=0.3).with_(**change), [0.0, 1.0], [1.0])
        with pytest.raises(StaleResultsError, match="other parameters"):
            run_jobs(other, path, processes=1)
    with pytest.raises(StaleResultsError, match="integrator 'heun' -> 'rk4'"):
        run_jobs(stability_map_jobs(PAPER.with_(duration=0.3), [0.0, 1.0], [1.0], integrator="rk4"), path,
                 processes=1)
    # another cell of the same grid (same parameters otherwise) extends the folder
    more = stability_map_jobs(PAPER.with_(duration=0.3), [0.0, 1.0, 0.5], [1.0])
    assert len(run_jobs(more, path, processes=1)) == 3


def test_results_of_an_older_softtip_are_refused_not_rewritten(tmp_path):
    from softtip_pin.studies.sweep import StaleResultsError

    path = tmp_path / "results.jsonl"
    run_jobs(_jobs(), path, processes=1)
    lines = path.read_text().splitlines()
    old = [{k: v for k, v in json.loads(x).items() if k not in ("cell", "setup")} for x in lines]
    path.write_text("".join(json.dumps(r) + "\n" for r in old))
    before = path.read_bytes()
    with pytest.raises(StaleResultsError, match="older softtip"):
        run_jobs(_jobs(), path, processes=1)
    assert path.read_bytes() == before


def test_cli_sweep_with_another_duration_is_one_line(tmp_path, capsys):
    from softtip_pin.cli import main

    base = ["sweep", "--knowledge", "0", "--kv", "1", "--processes", "1", "--out", str(tmp_path)]
    assert main([*base, "--duration", "0.2"]) == 0
    capsys.readouterr()
    assert main([*base, "--duration", "0.3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("softtip: error:") and err.count("\n") == 1 and "duration 0.2 -> 0.3" in err


def test_concurrent_sweep_on_the_same_file_is_refused(tmp_path):
    import fcntl

    from softtip_pin.studies.sweep import SweepBusyError

    path = tmp_path / "results.jsonl"
    with open(tmp_path / "results.jsonl.lock", "w") as other:  # what a running sweep holds
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SweepBusyError, match="another sweep"):
            run_jobs(_jobs(), path, processes=1)
    assert not path.exists()
    assert len(run_jobs(_jobs(), path, processes=1)) == 2  # once it is done


@pytest.mark.parametrize("junk", [b"[]", b"null", b'{"label": "w=+0.000,kv=1"}', b'{"label": 5, "cell": []}',
                                  b"\xff\xfe{\"label\": \"w=+0.000,kv=1\"}", b"42", b'"text"', b"{" * 5000])
def test_damaged_lines_are_rerun(tmp_path, junk):
    path = tmp_path / "results.jsonl"
    rows = run_jobs(_jobs(), path, processes=1)
    lines = path.read_bytes().splitlines()
    path.write_bytes(junk + b"\n" + lines[1] + b"\n")  # the first cell's line is damaged
    again = run_jobs(_jobs(), path, processes=1)
    assert [r["label"] for r in again] == [j.label for j in _jobs()]
    assert again[0]["final_e_n"] == rows[0]["final_e_n"]
    assert len(read_results(path)) == 2 and len(path.read_bytes().splitlines()) == 2  # rewritten, clean


def test_wrong_types_in_a_hashed_row_are_rerun(tmp_path):
    path = tmp_path / "results.jsonl"
    run_jobs(_jobs(), path, processes=1)
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    rows[0]["converged"] = "yes"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    again = run_jobs(_jobs(), path, processes=1)
    assert isinstance(again[0]["converged"], bool)


def test_duplicate_rows_are_resolved(tmp_path):
    path = tmp_path / "results.jsonl"
    run_jobs(_jobs(), path, processes=1)
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    contradicting = dict(rows[0], converged=not rows[0]["converged"], settling=123.0)
    path.write_text("".join(json.dumps(r) + "\n" for r in (rows[0], rows[1], contradicting, rows[1])))
    again = run_jobs(_jobs(), path, processes=1)
    assert len(again) == 2 and again[0]["settling"] == 123.0  # the last line of a cell wins
    assert len(path.read_text().splitlines()) == 2


def test_results_fifo_is_refused_without_blocking(tmp_path):
    import os

    os.mkfifo(tmp_path / "results.jsonl")
    with pytest.raises(SofttipError, match="not a regular file"):
        run_jobs(_jobs(), tmp_path / "results.jsonl", processes=1)


def _sweep_process(tmp_path):
    import subprocess
    import sys

    # 40 rollouts of 60 s: several seconds of work on the kernel (about 0.25 s a rollout here), so
    # the signal lands while the workers are in their rollouts, not after the sweep has ended
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "sweep", "--knowledge", "0:1:20", "--kv", "1,2",
                             "--duration", "60", "--processes", "2", "--backend", "processes", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    workers = []
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        workers = psutil.Process(proc.pid).children(recursive=True)
        time.sleep(0.1)
    assert len(workers) >= 2, proc.communicate(timeout=30)
    time.sleep(1.0)  # the workers are in their rollouts
    return proc, [w.pid for w in workers]


def _all_gone(pids, timeout=15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = []
        for pid in pids:
            try:
                if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                    alive.append(pid)
            except psutil.NoSuchProcess:
                pass
        if not alive:
            return True
        time.sleep(0.1)
    return False


def _reap(proc, pids):
    import os
    import signal

    for pid in [proc.pid, *pids]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.communicate(timeout=30)


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_workers_die_with_the_parent(tmp_path, sig):
    import signal

    proc, workers = _sweep_process(tmp_path)
    try:
        proc.send_signal(getattr(signal, sig))
        proc.wait(timeout=30)
        assert _all_gone(workers), f"workers outlived a sweep killed by {sig}"
        if sig == "SIGTERM":
            assert proc.returncode == 143
    finally:
        _reap(proc, workers)


@pytest.mark.slow
def test_second_ctrl_c_does_not_hang(tmp_path):
    import signal

    proc, workers = _sweep_process(tmp_path)
    try:
        proc.send_signal(signal.SIGINT)
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130 and "Traceback" not in err, err
        assert _all_gone(workers)
    finally:
        _reap(proc, workers)


@pytest.mark.slow
def test_sigterm_stops_a_threaded_sweep_promptly_and_keeps_its_cells(tmp_path):
    """Issue 22: the default sweep runs on the kernel's threads; SIGTERM still ends it at once (143), the cells
    finished are in results.jsonl, and a re-run runs only the others."""
    import signal
    import subprocess
    import sys

    argv = [sys.executable, "-m", "softtip_pin", "sweep", "--knowledge", "0:1:20", "--kv", "1,2", "--duration", "3",
            "--out", str(tmp_path)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = tmp_path / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (results.exists() and results.read_text().count("\n") >= 2):
        time.sleep(0.05)
    assert not psutil.Process(proc.pid).children(recursive=True)  # no worker processes: threads
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)  # a watchdog, not a speed: the whole sweep is about 40 s of CPU
    assert proc.returncode == 143 and "Traceback" not in err, err
    kept = read_results(results)
    assert 2 <= len(kept) < 40  # stopped: the sweep did not run on to its end
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} already in" in again.stdout
    assert len(read_results(results)) == 40


def test_a_failed_cell_is_reported_as_failed_never_timed(tmp_path, capsys):
    """Issue 28 item 6 / issue 29: Kv = 10 stops at t = 0.042 s (the sampled damping past its limit while the
    first press slips): the progress line, the CSV and the summary say failed, with when and why."""
    import csv

    from softtip_pin.cli import main

    assert main(["sweep", "--prior", "lever", "--knowledge", "1", "--kv", "1,10", "--duration", "1",
                 "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    err = captured.err
    assert "1 failed" in captured.out
    rows = {float(r["kv"]): r for r in csv.DictReader(open(tmp_path / "stability_map.csv"))}
    assert rows[10.0]["status"] == "failed" and rows[10.0]["settling_s"] == ""
    assert 0.0 < float(rows[10.0]["stopped_at_s"]) < 1.0 and "went through the surface" in rows[10.0]["why"]
    assert rows[1.0]["status"] == "settled" and rows[1.0]["why"] == ""
    assert "kv=10" in err and "FAILED at t = " in err and "not settled" not in err
