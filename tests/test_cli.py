"""The softtip command end to end: files written, summary, errors for a person, exit codes."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.cli import main

REQUIRED = ("t", "q", "v", "tau", "f_n", "f_t", "f_n_des", "f_t_des", "p", "theta_p")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["run", "--duration", "0.6", "--out", str(out)]) == 0
    return out


def test_run_writes_every_file(run_dir):
    for name in ("rollout.npz", "summary.json", "rollout.html", "forces.png", "errors.png", "contact.png",
                 "joints.png", "mifrenn.png"):
        assert (run_dir / name).is_file() and (run_dir / name).stat().st_size > 0, name
    with np.load(run_dir / "rollout.npz") as z:
        for key in REQUIRED:
            assert key in z.files
    s = json.loads((run_dir / "summary.json").read_text())
    for key in ("controller", "duration", "settling_n", "settling_t", "final_e_n", "final_e_t", "real_time_factor",
                "parameters"):
        assert key in s
    assert s["controller"] == "mifrenn" and s["duration"] == pytest.approx(0.6)
    assert not list(run_dir.glob(".*.tmp"))
    html = (run_dir / "rollout.html").read_text()
    assert "softtip-caption" in html and "<script" in html
    # offline: no script, style or image is fetched from anywhere
    assert not re.search(r'(src|href)="https?://', html)


def test_run_prints_summary_table(tmp_path, capsys):
    assert main(["run", "--duration", "0.2", "--controller", "oracle", "--no-html", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "settling time normal / tangent" in out and "wrote:" in out and "rollout.npz" in out


def test_plot_and_compare(run_dir, tmp_path, capsys):
    assert main(["plot", str(run_dir), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "forces.png").is_file()
    assert main(["compare", str(run_dir), str(run_dir / "rollout.npz"), "--out", str(tmp_path / "c.png")]) == 0
    out = capsys.readouterr().out
    assert "t_s normal [s]" in out and (tmp_path / "c.png").is_file()


@pytest.mark.parametrize("argv,needle", [
    (["run", "--controller", "pid"], "invalid choice"),
    (["run", "--duration", "-1"], "duration"),
    (["run", "--young-modulus", "nan"], "young_modulus"),
    (["run", "--surface-tilt", "3"], "tilt"),
    (["plot", "/nonexistent/dir"], "no rollout found"),
    (["view", "/nonexistent/rollout.npz"], "no rollout found"),
    (["compare", "/nonexistent"], "no rollout found"),
    (["sweep", "--kv", "a:b"], "--kv"),
])
def test_bad_arguments_one_line_nonzero(argv, needle, tmp_path):
    res = subprocess.run([sys.executable, "-m", "softtip_pin", *argv, *(["--out", str(tmp_path / "o")]
                          if argv[0] in ("run",) else [])], capture_output=True, text=True, timeout=120)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    assert needle in res.stderr, res.stderr
    assert res.stderr.strip().count("\n") == 0, "the error is one line"


def test_unwritable_out_dir(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "run", "--duration", "0.1", "--out",
                          str(blocker / "sub")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "cannot write to the output folder" in res.stderr
    assert res.stderr.strip().count("\n") == 0


def test_corrupt_rollout_file(tmp_path):
    bad = tmp_path / "rollout.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(st.SofttipError, match="not a softtip rollout"):
        st.Rollout.load(bad)
    assert main(["plot", str(tmp_path)]) == 2


def test_help_teaches():
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "run", "--help"], capture_output=True, text=True)
    assert res.returncode == 0
    for needle in ("rollout.npz", "summary.json", "examples:", "--young-modulus", "the true plant"):
        assert needle in res.stdout
    top = subprocess.run([sys.executable, "-m", "softtip_pin", "--help"], capture_output=True, text=True).stdout
    for cmd in ("run", "view", "plot", "compare", "sweep", "info", "check-urdf", "urdf"):
        assert cmd in top


def test_failed_rollout_writes_partial_and_exits_1(tmp_path, capsys):
    # a huge push on a stiff tip at a coarse step diverges: the partial rollout is still written
    code = main(["run", "--duration", "1.0", "--dt", "0.001", "--young-modulus", "5e9", "--f-n", "500",
                 "--no-html", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    if code == 0:
        pytest.skip("this plant did not diverge on this machine's arithmetic")
    assert code == 1 and "stopped early" in err
    assert (tmp_path / "rollout.npz").is_file() and (tmp_path / "summary.json").is_file()
    assert not st.Rollout.load(tmp_path / "rollout.npz").success


@pytest.mark.slow
def test_sweep_small_grid_and_resume(tmp_path, capsys):
    argv = ["sweep", "--knowledge", "0,1", "--kv", "1", "--duration", "1.0", "--processes", "2", "--out",
            str(tmp_path)]
    assert main(argv) == 0
    assert (tmp_path / "stability_map.png").is_file() and (tmp_path / "stability_map.csv").is_file()
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    assert len(lines) == 2
    assert main(argv) == 0  # resumes: nothing re-run
    assert (tmp_path / "results.jsonl").read_text().splitlines() == lines


@pytest.mark.parametrize("backend, duration", [("python", "60"), ("kernel", "20000")])
def test_ctrl_c_keeps_the_partial_rollout(tmp_path, backend, duration):
    import signal
    import time

    # the kernel runs 60 s in a fraction of the 6 s wait (about 3 us a step): a rollout that takes about a
    # minute here, thinned to keep it small, so that even a machine several times faster is still in it
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "run", "--duration", duration, "--no-html",
                             "--backend", backend, "--log-every", "100", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    r = st.Rollout.load(tmp_path / "rollout.npz")
    assert not r.success and 0 < r.t[-1] < float(duration) and np.isfinite(r.q).all()
    assert json.loads((tmp_path / "summary.json").read_text())["success"] is False
