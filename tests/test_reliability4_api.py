"""Round 4 (issue 27) of the attack, the Python API, batches and the scheduler: items 1, 2 (--scheduler), 9-12.

Every resource a caller can ask for (threads, processes, connections, memory, time) has a cap or an
up-front estimate; every number from outside is checked for type and range where it enters.
"""

import json
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from softtip_pin.cli.main import main
from softtip_pin.exceptions import ParameterError, SofttipError
from softtip_pin.physics.surface import Surface
from softtip_pin.sim import kernel

needs_kernel = pytest.mark.skipif(not kernel.available(), reason="the compiled kernel is not installed")

SWEEP = ["sweep", "--knowledge", "1", "--kv", "1", "--duration", "0.1"]


def _one_line_error(err: str) -> None:
    assert err.startswith("softtip: error: ") and err.strip().count("\n") == 0, err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def arm():
    from softtip_pin.robot.model import load_arm

    return load_arm()


def _run(arm, duration=0.01, **kw):
    from softtip_pin.sim.scenario import PAPER, scenario_run

    return scenario_run(PAPER.with_(duration=duration), "mifrenn", arm=arm, **kw)


def _child(code: str, *, address_space: int | None = None, timeout: float = 240) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter, under an address-space limit (bytes above its own VmSize at start)."""
    pre = ""
    if address_space is not None:
        pre = textwrap.dedent(f"""
            import resource
            vm = [int(x.split()[1]) * 1024 for x in open("/proc/self/status") if x.startswith("VmSize:")][0]
            lim = vm + {int(address_space)}
            resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
        """)
    return subprocess.run([sys.executable, "-c", "import softtip_pin.sim.batch, softtip_pin.cli.main\n" + pre +
                           textwrap.dedent(code)], capture_output=True, text=True, timeout=timeout)


# --- item 1: threads and processes capped; a thread that cannot start is an exception, never SIGABRT ------------
@needs_kernel
@pytest.mark.parametrize("threads", [1000, 2**40, 0, -3, "2", 2.0, True])
def test_threads_outside_the_cap_are_refused_in_one_line(arm, threads):
    from softtip_pin.sim.batch import simulate_batch
    from softtip_pin.sim.resources import thread_cap

    run = _run(arm)
    with pytest.raises(ParameterError, match=r"^threads = .*expected") as e:
        simulate_batch([run], threads=threads)
    assert "\n" not in str(e.value)
    if isinstance(threads, int) and threads > 1:
        assert f"[1, {thread_cap()[0]}]" in str(e.value)
    assert not run.controller.network.frozen if hasattr(run.controller.network, "frozen") else True


def test_the_caps_follow_the_memory(monkeypatch):
    from softtip_pin.sim import resources

    n_free, _ = resources.thread_cap()
    assert resources.MIN_CAP <= n_free <= resources.HARD_CAP or n_free < resources.MIN_CAP
    monkeypatch.setattr(resources, "memory_limit", lambda: 2 * resources.thread_address_space(10))
    n, why = resources.thread_cap()
    assert 1 <= n <= 10 and "MiB" in why
    assert resources.thread_address_space(n) <= resources.memory_limit() // 2
    import softtip_pin.robot.model as model

    monkeypatch.setattr(model, "_available_memory", lambda: 6 * resources.WORKER_MEMORY)
    assert resources.process_cap()[0] == 3
    with pytest.raises(ParameterError, match=r"--processes = 4 .*\[1, 3\]"):
        resources.check_processes("--processes", 4)


@needs_kernel
def test_thread_start_failure_raises_and_joins_instead_of_aborting():
    """1000 threads under an address-space limit: the threads started are joined, a Python exception raised."""
    r = _child("""
        from softtip_pin.sim import kernel
        try:
            kernel._load().run_batch(lambda: None, 1000, lambda i, o: None)
        except RuntimeError as e:
            print("RAISED", e)
        else:
            print("RAN")
    """, address_space=400 * 1024**2)
    assert r.returncode == 0, (r.returncode, r.stderr[-400:])  # -6 (SIGABRT) before
    assert "RAISED softtip batch: cannot start thread" in r.stdout, r.stdout


@needs_kernel
def test_thread_start_failure_through_simulate_batch_is_a_softtip_error():
    r = _child("""
        from softtip_pin.robot.model import load_arm
        from softtip_pin.sim.batch import simulate_batch
        from softtip_pin.sim.scenario import PAPER, scenario_run
        from softtip_pin.exceptions import SofttipError
        arm = load_arm()
        run = scenario_run(PAPER.with_(duration=0.01), "mifrenn", arm=arm)
        try:
            from softtip_pin.sim import resources
            resources.thread_cap = lambda: (4096, "patched")  # past the cap: the C++ failure path itself
        except ImportError:  # main before round 4: no cap
            pass
        import resource
        vm = [int(x.split()[1]) * 1024 for x in open("/proc/self/status") if x.startswith("VmSize:")][0]
        lim = vm + 400 * 1024**2
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
        try:
            simulate_batch([run], threads=4000)
        except SofttipError as e:
            print("ERROR", e)
    """)
    assert r.returncode == 0, (r.returncode, r.stderr[-400:])
    assert "ERROR cannot start thread" in r.stdout and "threads=N" in r.stdout, r.stdout


@needs_kernel
def test_sweep_processes_1024_under_a_4gb_limit_is_one_line(tmp_path):
    r = _child(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_AS, (4 * 1024**3, 4 * 1024**3))
        from softtip_pin.cli.main import main
        sys.exit(main({[*SWEEP, "--processes", "1024", "--out", str(tmp_path / "o")]!r}))
    """)
    assert r.returncode == 2, (r.returncode, r.stderr[-400:])  # -6 (SIGABRT) before
    _one_line_error(r.stderr)
    assert "--processes = 1024" in r.stderr and not (tmp_path / "o").exists()


def test_sweep_processes_above_the_cap_is_refused_on_every_backend(tmp_path, capsys):
    """Held before (the old fixed [1, 1024]); now the cap of sim/resources.py, on every backend."""
    for backend in ("threads", "processes"):
        assert main([*SWEEP, "--backend", backend, "--processes", "5000", "--out", str(tmp_path / backend)]) == 2
        err = capsys.readouterr().err
        _one_line_error(err)
        assert "--processes = 5000" in err and not (tmp_path / backend).exists()


# --- items 2 and 9: --scheduler, checked where it enters; a connection bounded in time, SIGTERM honoured ----------
@pytest.mark.parametrize("address", ["tls://127.0.0.1:1", "ucx://127.0.0.1:1", "http://127.0.0.1:80",
                                     "tcp://127.0.0.1:99999", "tcp://127.0.0.1", "127.0.0.1:1:2", "inproc://x",
                                     "tcp://a b:1", "x" * 400])
def test_scheduler_addresses_other_than_tcp_are_refused(address, tmp_path, capsys):
    code = main([*SWEEP, "--backend", "dask", "--scheduler", address, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2, err
    _one_line_error(err)
    assert "--scheduler" in err and "tcp://HOST:PORT" in err and not (tmp_path / "o").exists()


def test_a_tcp_address_is_normalised():
    from softtip_pin.studies.sweep import check_scheduler

    assert check_scheduler("127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert check_scheduler("TCP://localhost:08786") == "tcp://localhost:8786"
    assert check_scheduler("tcp://[::1]:8786") == "tcp://[::1]:8786"


class _FakeServer:
    """A TCP server on 127.0.0.1 that accepts and then sends ``reply`` (or nothing) and holds the connection."""

    def __init__(self, reply: bytes | None) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.reply, self.accepted, self.conns = reply, threading.Event(), []
        self.stop = False
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self.stop:
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(c)
            if self.reply:
                try:
                    c.sendall(self.reply)
                except OSError:
                    pass
            self.accepted.set()

    def close(self) -> None:
        self.stop = True
        self.thread.join(5)
        for c in self.conns:
            c.close()
        self.sock.close()


HTTP = b"HTTP/1.0 200 OK\r\nContent-Type: text/html\r\nContent-Length: 5\r\n\r\nhello"
HUGE_FRAME = (1).to_bytes(8, "little") + (2**40).to_bytes(8, "little")  # one frame of 2^40 bytes announced


@pytest.mark.parametrize("reply", [HTTP, HUGE_FRAME, None], ids=["http", "huge-frame", "silent"])
def test_a_server_that_is_no_scheduler_is_one_line_naming_the_address(reply):
    pytest.importorskip("distributed")
    from softtip_pin.studies.sweep import _connect

    srv = _FakeServer(reply)
    try:
        address = f"tcp://127.0.0.1:{srv.port}"
        with pytest.raises(SofttipError) as e:
            _connect(address, timeout=2.0)
    finally:
        srv.close()
    msg = str(e.value)
    assert f"Dask scheduler at {address}" in msg and "\n" not in msg and "out of memory" not in msg, msg
    assert not isinstance(e.value, MemoryError)


def test_sweep_pointed_at_an_http_server_is_not_out_of_memory(tmp_path, capsys):
    pytest.importorskip("distributed")
    srv = _FakeServer(HTTP)
    try:
        code = main([*SWEEP, "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{srv.port}", "--out",
                     str(tmp_path / "o")])
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert code != 0
    _one_line_error(err)
    assert f"127.0.0.1:{srv.port}" in err and "out of memory" not in err and "--duration" not in err, err


@pytest.mark.slow
def test_sigterm_while_connecting_to_a_silent_scheduler_exits_143(tmp_path):
    """The connect timeout patched to 600 s: an exit 143 well inside it is the signal's, not the timeout's."""
    pytest.importorskip("distributed")
    srv = _FakeServer(None)
    try:
        code = textwrap.dedent(f"""
            import sys
            import softtip_pin.studies.sweep as sw
            sw.CONNECT_TIMEOUT = 600.0
            from softtip_pin.cli.main import main
            sys.exit(main({[*SWEEP, "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{srv.port}", "--out",
                            str(tmp_path / "o")]!r}))
        """)
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            assert srv.accepted.wait(120), "the sweep never connected"
            time.sleep(0.3)
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=120)  # before: no exit in 60 s, SIGTERM ignored
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    finally:
        srv.close()
    assert proc.returncode == 143, (proc.returncode, err[-400:])
    assert "Traceback" not in err


def test_a_silent_scheduler_times_out_in_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import softtip_pin.studies.sweep as sw

    monkeypatch.setattr(sw, "CONNECT_TIMEOUT", 1.0, raising=False)
    srv = _FakeServer(None)
    try:
        code = main([*SWEEP, "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{srv.port}", "--out",
                     str(tmp_path / "o")])
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert code != 0
    _one_line_error(err)
    assert f"Dask scheduler at tcp://127.0.0.1:{srv.port}" in err, err


# --- item 10: the Python API's inputs, each a ParameterError naming the field --------------------------------------
@needs_kernel
def test_simulate_batch_of_non_runs_names_the_index():
    from softtip_pin.sim.batch import simulate_batch

    with pytest.raises(ParameterError, match=r"^runs\[0\] = 1 .*a BatchRun"):
        simulate_batch([1, 2])
    with pytest.raises(ParameterError, match=r"^runs\[0\] = 'abc'"):
        simulate_batch(iter(["abc"]), keep=False)


def test_from_description_names_a_missing_field():
    with pytest.raises(ParameterError, match=r"surface center .*a cylinder needs center, axis, radius"):
        Surface.from_description({"kind": "cylinder", "radius": 0.05})
    with pytest.raises(ParameterError, match=r"surface radius"):
        Surface.from_description({"kind": "sphere", "center": [0, 0, 0]})
    with pytest.raises(ParameterError, match=r"surface kind"):
        Surface.from_description({"kind": "torus"})
    with pytest.raises(ParameterError, match=r"surface normal"):
        Surface.from_description({"normal": "abc"})
    with pytest.raises(ParameterError, match=r"^surface = 'list'"):
        Surface.from_description([1, 2])
    # what describe() writes still reads back
    for s in (Surface.planar(0.01, 0.2), Surface.sphere((0, 0, -0.3), 0.3), Surface.cylinder((0, 0, 1), (0, 1, 0), 1,
                                                                                           inside=True)):
        assert Surface.from_description(json.loads(json.dumps(s.describe()))) == s


@pytest.mark.parametrize("center", [(1e308, 0, 0), (0, 0, -1e8)])
def test_a_sphere_too_far_away_is_refused_at_construction(center):
    with pytest.raises(ParameterError, match=r"sphere center .*\|coordinates\| <= 1e\+07"):
        Surface.sphere(center, 1e6)
    with pytest.raises(ParameterError, match=r"cylinder center"):
        Surface.cylinder(center, (0, 1, 0), 1e6)


def test_tangents_refuse_a_zero_normal_instead_of_dividing_by_zero():
    with pytest.raises(ParameterError, match="surface normal"):
        Surface().tangents(np.zeros(3))
    t1, t2, _ = Surface().tangents(np.array([0.0, 0.0, 1.0]))
    assert np.allclose(t1, [1, 0, 0]) and np.allclose(t2, [0, 1, 0])


# --- item 12: silently wrong, no more ----------------------------------------------------------------------------
@needs_kernel
@pytest.mark.parametrize("where", [0, 1, 2])
def test_none_in_a_batch_is_refused_with_its_index(arm, where):
    from softtip_pin.sim.batch import simulate_batch

    runs: list = [_run(arm), _run(arm)]
    runs.insert(where, None)
    with pytest.raises(ParameterError, match=rf"^runs\[{where}\] = None"):
        simulate_batch(runs)  # before: [run, None, run] gave 1 rollout, [None, run, run] gave []
    runs = [_run(arm), _run(arm)]
    runs.insert(where, None)
    with pytest.raises(ParameterError, match=rf"^runs\[{where}\] = None"):
        simulate_batch(iter(runs), keep=False)


def test_an_axis_whose_norm_overflows_stays_a_cylinder():
    s = Surface.cylinder((0, 0, 0), (0, 1e308, 1e308), 0.05)  # before: axis (0, 0, 0), a sphere's field
    assert s.kind == "cylinder"
    assert np.allclose(s.axis, (0.0, 2**-0.5, 2**-0.5), rtol=0, atol=1e-15)
    assert abs(np.linalg.norm(s.axis) - 1.0) < 1e-15
    x = np.array([0.3, 0.0, 0.0])  # on the x axis: ρ = 0.3 from the axis
    assert s.phi(x) == pytest.approx(0.3 - 0.05, abs=1e-15)
    with pytest.raises(ParameterError, match="sphere normal"):  # a zero-length normal stays refused
        Surface.sphere((0, 0, 0), 1.0, normal=(0, 0, 1e-300))


@pytest.mark.parametrize("inside", ["false", "true", 0, 1, None, [True]])
def test_inside_must_be_a_real_boolean(inside):
    d = Surface.sphere((0, 0, -0.3), 0.3).describe()
    d["inside"] = inside  # before: bool("false") is True, a bowl
    with pytest.raises(ParameterError, match=r"surface inside"):
        Surface.from_description(d)
    d["inside"] = False
    assert Surface.from_description(d).inside is False


def _backends():
    return ["python", "kernel"] if kernel.available() else ["python"]


@pytest.mark.parametrize("backend", _backends())
@pytest.mark.parametrize("n", [-5, -1, 2.0, "3", True, None])
def test_advance_refuses_what_is_not_a_step_count_on_both_backends(arm, backend, n):
    loop = _loop(arm, backend)
    k0 = _k(loop)
    with pytest.raises(ParameterError, match=r"^n_steps = "):
        loop.advance(n)  # before, the Python loop: -5 gave "ok" and the step counter -5
    assert _k(loop) == k0
    ch = loop.advance(3)
    assert ch.status == "ok" and _k(loop) == k0 + 3


@pytest.mark.parametrize("backend", _backends())
def test_advance_too_far_is_refused_with_the_estimate(arm, backend):
    loop = _loop(arm, backend)
    with pytest.raises(ParameterError, match=r"^n_steps = 10000000000 .* GB, over the .*advance in chunks"):
        loop.advance(10**10)  # before: MemoryError (74.5 GiB) on both
    assert loop.advance(2).status == "ok"


def _loop(arm, backend):
    from softtip_pin.sim.scenario import PAPER, scenario_run
    from softtip_pin.sim.simulate import start_loop

    run = scenario_run(PAPER.with_(duration=0.01), "damping", arm=arm)
    return start_loop(arm, run.plant, run.controller, run.q0, run.v0, run.dt, backend=backend)


def _k(loop):
    return int(loop.state.k) if hasattr(loop, "state") and hasattr(loop.state, "k") else int(loop.k)


# --- item 11: memory ---------------------------------------------------------------------------------------------
@needs_kernel
def test_a_slowly_prepared_generator_is_handed_back_as_it_runs(arm):
    """Preparing slower than running: before, nothing was handed back until the generator ended (174 → 557 MB)."""
    from softtip_pin.sim.batch import simulate_batch

    threads, n = 2, 30
    yielded, reported, worst = [0], [0], [0]

    def runs():
        for _ in range(n):
            r = _run(arm, duration=0.002)
            time.sleep(0.01)  # a slow preparation (the runs themselves take about a millisecond)
            worst[0] = max(worst[0], yielded[0] - reported[0])
            yielded[0] += 1
            yield r

    def on_result(i, r):
        assert r.success
        reported[0] += 1

    assert simulate_batch(runs(), threads=threads, keep=False, on_result=on_result) is None
    assert reported[0] == n
    assert worst[0] <= 2 * threads, worst  # at most two a thread prepared and not handed back


@needs_kernel
def test_a_run_too_long_for_memory_is_refused_up_front_as_simulate_refuses_it(arm):
    from softtip_pin.sim.batch import BatchRun, simulate_batch

    base = _run(arm)
    kw = {k: getattr(base, k) for k in ("arm", "tip", "surface", "controller", "q0")}
    with pytest.raises(ParameterError, match=r"^duration = 100000.0 .*fits in memory") as e:
        simulate_batch([BatchRun(duration=1e5, dt=1e-4, **kw)])  # before: MemoryError
    with pytest.raises(ParameterError) as e_alone:
        BatchRun(duration=1e5, dt=1e-4, **kw).simulate_alone()
    assert str(e.value) == str(e_alone.value)
    with pytest.raises(ParameterError, match=r"^duration = 100000.0"):
        simulate_batch(iter([BatchRun(duration=1e5, dt=1e-4, **kw)]), keep=False)


def _budget_for(monkeypatch, arm, n_runs: float) -> float:
    """Set the rollout budget to hold ``n_runs`` kept 0.01 s rollouts (one run alone always fits)."""
    import softtip_pin.sim.rollout_log as rl
    from softtip_pin.sim.simulate import _logged_width

    run = _run(arm)
    one = rl.rollout_memory(int(round(run.duration / run.dt)) + 1, arm.nq, arm.nv, _logged_width(run.controller))
    monkeypatch.setattr(rl, "rollout_budget", lambda: int(n_runs * one))
    return one


@needs_kernel
def test_kept_rollouts_of_a_list_are_estimated_before_anything_runs(arm, monkeypatch):
    from softtip_pin.sim.batch import simulate_batch

    _budget_for(monkeypatch, arm, 3.5)
    runs = [_run(arm) for _ in range(6)]
    seen = []
    with pytest.raises(ParameterError, match=r"^runs = '6 runs' .*kept rollouts fit in memory.*keep=False"):
        simulate_batch(runs, on_result=lambda i, r: seen.append(i))
    assert seen == []  # refused before any ran
    assert simulate_batch(runs[:3]) is not None  # within the budget
    assert simulate_batch([_run(arm) for _ in range(6)], keep=False) is None  # nothing kept: no bound


@needs_kernel
def test_kept_rollouts_of_a_generator_stop_at_the_budget_and_stay_available(arm, monkeypatch):
    from softtip_pin.sim.batch import simulate_batch

    _budget_for(monkeypatch, arm, 3.5)
    pulled = [0]

    def runs():
        for _ in range(10):
            pulled[0] += 1
            yield _run(arm)

    with pytest.raises(ParameterError, match=r"^runs\[3\] = 'one run more' .*budget.*\.rollouts") as e:
        simulate_batch(runs(), threads=2)
    kept = e.value.rollouts
    assert len(kept) == 3 and all(r is not None and r.success for r in kept)  # the finished, not lost
    assert pulled[0] == 4  # no run pulled past the refused one
    alone = _run(arm).simulate_alone()
    assert kept[0].q.tobytes() == alone.q.tobytes()
