"""Issue 12: bad flags, damaged rollouts, output folders, signals, terminals: one line each, nothing mixed or hung."""

import io
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from bounds import allocates_at_most

import softtip_pin as st
from softtip_pin.cli import main
from softtip_pin.sim.scenario import PAPER, run_scenario


def _one_line_error(err: str) -> None:
    assert err.startswith("softtip: error: ") and err.strip().count("\n") == 0, err
    assert "Traceback" not in err


def _softtip(*argv, timeout=120, env=None, encoding="utf-8"):
    return subprocess.run([sys.executable, "-m", "softtip_pin", *argv], capture_output=True, encoding=encoding,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def rollout(arm):
    return run_scenario(PAPER.with_(duration=0.1), "damping", arm=arm)


@pytest.fixture(scope="module")
def good_npz(rollout, tmp_path_factory):
    return rollout.save(tmp_path_factory.mktemp("good") / "rollout.npz")


# --- hole 8: flags refused before anything is allocated -------------------------------------------------
@pytest.mark.parametrize("argv,needle", [
    (["run", "--theta0", "inf"], "--theta0"),
    (["run", "--theta0", "nan"], "--theta0"),
    (["run", "--seed", "-1"], "--seed"),
    (["run", "--dt", "1e-300"], "--dt"),
    (["run", "--dt", "0.0003"], "divides the control period"),
    (["run", "--duration", "1e5", "--dt", "1e-6"], "shorten --duration or raise --dt"),
    (["run", "--kv", "inf"], "--kv"),
    (["run", "--surface-height", "nan"], "--surface-height"),
    (["sweep", "--scenario", "foo"], "--scenario"),
    (["sweep", "--duration", "nan"], "--duration"),
    (["sweep", "--duration", "1e9"], "--duration"),
    (["sweep", "--knowledge", "0:1:1000000000"], "--knowledge"),
    (["sweep", "--kv", "0,inf"], "--kv"),
    (["sweep", "--processes", "0"], "--processes"),
    (["view", ".", "--seconds", "nan"], "--seconds"),
])
def test_bad_flags_one_line_before_allocating(argv, needle, tmp_path, capsys):
    with allocates_at_most(256 << 20):  # a billion-cell grid or a 1e9 s log would be gigabytes
        assert main([*argv, *([] if argv[0] == "view" else ["--out", str(tmp_path / "o")])]) == 2
    err = capsys.readouterr().err
    _one_line_error(err)
    assert needle in err
    assert not (tmp_path / "o" / "results.jsonl").exists() and not (tmp_path / "o" / "rollout.npz").exists()


# --- hole 8: damaged rollout files ----------------------------------------------------------------------
def _npz(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _arrays(good_npz) -> dict:
    with np.load(good_npz) as z:
        return {k: z[k] for k in z.files}


def _damaged(kind: str, good_npz: Path) -> bytes:
    data = good_npz.read_bytes()
    if kind == "empty":
        return b""
    if kind == "truncated":
        return data[: len(data) // 2]
    if kind == "bit_flipped":
        with zipfile.ZipFile(good_npz) as zf:
            info = zf.getinfo("q.npy")
        b = bytearray(data)
        b[info.header_offset + 30 + len(info.filename) + info.compress_size // 2] ^= 0x10  # inside q's data
        return bytes(b)
    a = _arrays(good_npz)
    if kind == "wrong_shape":
        a["q"] = a["q"][:-3]
    elif kind == "transposed":
        a["o4"] = a["o4"].T.copy()
    elif kind == "three_d":
        a["tau"] = a["tau"][:, :, None]
    elif kind == "strings":
        a["f_n"] = np.array(["x"] * len(a["t"]))
    elif kind == "missing_field":
        del a["f_n_des"]
    elif kind == "bad_header":
        a["header_json"] = np.array("[1, 2")
    elif kind == "header_not_dict":
        a["header_json"] = np.array("[]")
    elif kind == "nan_time":
        a["t"] = a["t"].copy()
        a["t"][3] = np.nan
    elif kind == "not_a_zip":
        return b"PK\x03\x04 not really"
    return _npz(a)


DAMAGE = ["empty", "truncated", "bit_flipped", "wrong_shape", "transposed", "three_d", "strings", "missing_field",
          "bad_header", "header_not_dict", "nan_time", "not_a_zip"]


@pytest.mark.parametrize("kind", DAMAGE)
@pytest.mark.parametrize("command", ["plot", "compare", "view"])
def test_damaged_rollout_refused_in_one_line(kind, command, good_npz, tmp_path, capsys):
    bad = tmp_path / "rollout.npz"
    bad.write_bytes(_damaged(kind, good_npz))
    argv = [command, str(tmp_path)] + (["--seconds", "0.1"] if command == "view" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    _one_line_error(err)
    assert "rollout" in err


def _bomb(path: Path, unpacked: int) -> None:
    """A rollout.npz whose 't' is ``unpacked`` bytes of zeros: deflate makes it ~1000x smaller."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                   "shape": (unpacked // 8,)})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("t.npy", "w", force_zip64=True) as fh:
            fh.write(header.getvalue())  # magic and header: shape (unpacked / 8,) of float64
            chunk = bytes(16 << 20)
            left = unpacked
            while left > 0:
                fh.write(chunk[: min(left, len(chunk))])
                left -= len(chunk)


def test_rollout_that_unpacks_over_the_cap_is_refused_fast(tmp_path, monkeypatch):
    import softtip_pin.sim.rollout as ro

    monkeypatch.setattr(ro, "MAX_UNPACKED_BYTES", 64 << 20)
    _bomb(tmp_path / "rollout.npz", 256 << 20)
    assert (tmp_path / "rollout.npz").stat().st_size < 1 << 20
    with allocates_at_most(16 << 20), pytest.raises(st.SofttipError, match="claims|bytes"):
        st.Rollout.load(tmp_path / "rollout.npz")  # refused from the header: nothing of the 256 MB unpacked


@pytest.mark.slow
def test_four_megabytes_that_unpack_to_four_gigabytes(tmp_path):
    _bomb(tmp_path / "rollout.npz", 4 << 30)
    size = (tmp_path / "rollout.npz").stat().st_size
    assert size < 8 << 20
    code = ("import resource, sys; from softtip_pin.cli import main; "
            f"rc = main(['plot', {str(tmp_path)!r}]); "
            "print(rc, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    rc, maxrss_kb = res.stdout.split()
    assert rc == "2", res.stderr
    _one_line_error(res.stderr)
    assert int(maxrss_kb) < 1_000_000, maxrss_kb  # the 4 GB were never unpacked


def test_rollout_fifo_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "rollout.npz")
    res = _softtip("plot", str(tmp_path), timeout=60)
    assert res.returncode == 2 and "not a regular file" in res.stderr
    _one_line_error(res.stderr)


def test_saved_rollout_still_loads(rollout, good_npz):
    assert st.Rollout.load(good_npz).equals(rollout)


# --- hole 7: an output folder is one run ----------------------------------------------------------------
def test_no_html_run_leaves_nothing_of_the_previous_run(tmp_path):
    # the previous run is softtip's (its manifest records its files); issue 20: files softtip did not write
    # are never removed (tests/test_reliability3.py)
    assert main(["run", "--controller", "mifrenn", "--duration", "0.3", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "rollout.html").exists() and (tmp_path / "mifrenn.png").exists()
    (tmp_path / "notes.txt").write_text("the user's own file")
    assert main(["run", "--controller", "oracle", "--duration", "0.3", "--no-html", "--force", "--out",
                 str(tmp_path)]) == 0
    assert not (tmp_path / "rollout.html").exists() and not (tmp_path / "mifrenn.png").exists()
    assert (tmp_path / "forces.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((tmp_path / "summary.json").read_text())["controller"] == "oracle"
    assert (tmp_path / "notes.txt").read_text() == "the user's own file"


def test_second_run_into_the_same_folder_is_refused(tmp_path):
    from softtip_pin.sim import kernel

    # a rollout that runs for about a minute (thinned on the kernel), ended by the SIGINT below
    long = ["--duration", "20000", "--log-every", "100"] if kernel.available() else ["--duration", "60"]
    first = subprocess.Popen([sys.executable, "-m", "softtip_pin", "run", *long, "--no-html", "--out", str(tmp_path)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().startswith("softtip run:")  # printed once the folder is locked
        res = _softtip("run", "--duration", "0.1", "--no-html", "--out", str(tmp_path))
        assert res.returncode == 2 and "being written by another softtip command" in res.stderr
        _one_line_error(res.stderr)
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    assert first.returncode == 130


def test_sigterm_keeps_the_partial_rollout_and_exits_143(tmp_path):
    # the Python loop: with the compiled kernel a signal that lands inside a Python controller's callback
    # prints "Exception ignored in: 'softtip'" (the kernel's, as for Ctrl-C: tests/test_cli.py)
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "run", "--duration", "60", "--no-html",
                             "--backend", "python", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().startswith("softtip run:")
    time.sleep(2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    r = st.Rollout.load(tmp_path / "rollout.npz")
    assert not r.success and 0 < r.t[-1] < 60 and np.isfinite(r.q).all()
    assert json.loads((tmp_path / "summary.json").read_text())["success"] is False


# --- hole 8: a terminal that is not UTF-8 ---------------------------------------------------------------
@pytest.mark.parametrize("encoding", ["ascii", "latin-1"])
def test_non_utf8_terminal(encoding):
    env = dict(os.environ, PYTHONIOENCODING=encoding, LC_ALL="C", LANG="C")
    res = _softtip("info", env=env, encoding=encoding)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr and "gravity torque" in res.stdout
    res = _softtip("run", "--controller", "nonesuch", env=env, encoding=encoding)
    assert res.returncode == 2 and "Traceback" not in res.stderr


def test_memory_estimate_counts_only_the_kept_samples():
    from softtip_pin.cli.flags import check_rollout_fits
    from softtip_pin.exceptions import ParameterError
    from softtip_pin.sim import kernel

    with pytest.raises(ParameterError, match="or --log-every"):
        check_rollout_fits(20000.0, 1e-3, log_every=1)  # 2e7 samples: about 20 GB
    # a command without --log-every (the sweep): the remedy does not name it
    with pytest.raises(ParameterError, match="shorten --duration or raise --dt") as refused:
        check_rollout_fits(20000.0, 1e-3, "each rollout")
    assert "--log-every" not in str(refused.value)
    with pytest.raises(ParameterError):  # the Python backend logs every step, then thins
        check_rollout_fits(20000.0, 1e-3, log_every=100, backend="python")
    if kernel.available():  # the kernel allocates the 2e5 kept rows only
        assert check_rollout_fits(20000.0, 1e-3, log_every=100, backend="kernel") == 200001
        # ... but draws a noisy sensor's noise for the whole rollout up front: 1e8 samples, 4.8 GB
        from softtip_pin.physics.sensors import WristSensor
        from softtip_pin.robot.model import _available_memory

        with pytest.raises(ParameterError):
            check_rollout_fits(1e5, 1e-3, log_every=100, backend="kernel", sensor=WristSensor(noise=0.01))
        if _available_memory() >= 4 * 1024**3:  # the 1e6 kept rows alone (1 GB) fit
            assert check_rollout_fits(1e5, 1e-3, log_every=100, backend="kernel", sensor=WristSensor()) == 1000001
