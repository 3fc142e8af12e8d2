"""simulate_batch: many rollouts on the kernel's C++ threads give the bits of each run alone (issue 22)."""

import threading

import numpy as np
import pytest

from softtip_pin.sim import kernel

pytestmark = pytest.mark.skipif(not kernel.available(), reason="the compiled kernel is not installed")

from softtip_pin.exceptions import ParameterError  # noqa: E402
from softtip_pin.robot.model import load_arm  # noqa: E402
from softtip_pin.sim.batch import simulate_batch  # noqa: E402
from softtip_pin.sim.rollout import ARRAY_FIELDS  # noqa: E402
from softtip_pin.sim.scenario import PAPER, SCENARIOS, scenario_run  # noqa: E402

ARM = load_arm()

# every compiled controller, each integrator, a noisy sensor, a curved surface, a control period and log_every
CASES = [
    ("paper", "mifrenn", "heun", {}, 1),
    ("paper", "mifrenn", "rk4", {"mifrenn.knowledge": -0.5, "gains.kv": 0.3}, 3),
    ("paper", "adaptive", "euler", {}, 1),
    ("paper", "oracle", "heun", {"control_period": 0.002}, 2),
    ("paper", "nominal", "heun", {}, 1),
    ("paper", "damping", "heun", {}, 1),
    ("noisy", "mifrenn", "heun", {}, 1),
    ("press-sphere", "mifrenn", "heun", {}, 1),
    ("tilt", "adaptive", "rk4", {}, 1),
]


def _runs(duration=0.4):
    return [scenario_run(SCENARIOS[name].with_(duration=duration, **changes), ctrl, arm=ARM, integrator=integ,
                         log_every=every) for name, ctrl, integ, changes, every in CASES]


def _same(a, b):
    assert a.success == b.success and a.message == b.message
    for f in ARRAY_FIELDS:
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), f  # bit for bit, NaN included
    assert sorted(a.internals) == sorted(b.internals)
    for k in a.internals:
        assert a.internals[k].tobytes() == b.internals[k].tobytes(), k


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_batch_is_bit_identical_to_one_at_a_time(threads):
    batch_runs, alone_runs = _runs(), _runs()
    seen = []
    out = simulate_batch(batch_runs, threads=threads, on_result=lambda i, r: seen.append(i))
    assert sorted(seen) == list(range(len(CASES)))
    for run_b, run_a, rb in zip(batch_runs, alone_runs, out, strict=True):
        ra = run_a.simulate_alone()
        assert rb.meta["batch"] and rb.meta["backend"] == "kernel"
        _same(rb, ra)
        # the controller's state is copied back as simulate does (a MiFRENN's network, the integrators)
        assert run_b.controller.I_n == run_a.controller.I_n and run_b.controller.targets == run_a.controller.targets
        if hasattr(run_a.controller, "network"):
            assert run_b.controller.network.beta.tobytes() == run_a.controller.network.beta.tobytes()


def test_many_runs_from_a_generator_in_order():
    n = 21
    sc = PAPER.with_(duration=0.05)
    runs = [scenario_run(sc.with_(**{"gains.kv": 0.1 + 0.05 * i}), "mifrenn", arm=ARM) for i in range(n)]
    ref = [scenario_run(sc.with_(**{"gains.kv": 0.1 + 0.05 * i}), "mifrenn", arm=ARM).simulate_alone()
           for i in range(n)]
    for rb, ra in zip(simulate_batch(iter(runs), threads=2), ref, strict=True):
        _same(rb, ra)
    got = {}
    again = [scenario_run(sc.with_(**{"gains.kv": 0.1 + 0.05 * i}), "mifrenn", arm=ARM) for i in range(n)]
    assert simulate_batch(again, threads=2, keep=False, on_result=got.__setitem__) is None
    for i, ra in enumerate(ref):
        _same(got[i], ra)


def test_a_failing_run_has_its_alone_message_and_the_others_run():
    bad = PAPER.with_(duration=0.5, **{"tip.young_modulus": 100.0})  # far too soft: the tip goes through
    runs = [scenario_run(bad, "mifrenn", arm=ARM), scenario_run(PAPER.with_(duration=0.1), "mifrenn", arm=ARM)]
    alone = scenario_run(bad, "mifrenn", arm=ARM).simulate_alone()
    assert not alone.success
    out = simulate_batch(runs, threads=2)
    _same(out[0], alone)
    assert out[1].success


def test_shared_controller_or_python_controller_is_refused():
    run = scenario_run(PAPER.with_(duration=0.05), "mifrenn", arm=ARM)
    with pytest.raises(ParameterError, match="one controller object per run"):
        simulate_batch([run, run])
    own = scenario_run(PAPER.with_(duration=0.05), lambda t, q, v, s: np.zeros(3), arm=ARM)
    with pytest.raises(ParameterError, match="Python code"):
        simulate_batch([own])


def test_interruption_stops_promptly_and_keeps_the_finished():
    """A KeyboardInterrupt (what Ctrl-C and the CLI's SIGTERM handler raise) ends the batch within ~20 ms.

    The slow rollouts are 3 hours of simulated time (about 20 min of CPU each, their log thinned): the
    watchdog (bounds.finishes, 300 s) only ends if they were stopped, at any load."""
    from bounds import finishes

    quick = [scenario_run(PAPER.with_(duration=0.05), "mifrenn", arm=ARM) for _ in range(2)]
    slow = [scenario_run(PAPER.with_(duration=10800.0), "mifrenn", arm=ARM, log_every=1000) for _ in range(2)]
    got = []
    caller = []

    def on_result(i, r):
        got.append(i)
        assert threading.get_ident() == caller[0]  # results are built in the calling thread
        if len(got) == 2:
            raise KeyboardInterrupt

    def batch():
        caller.append(threading.get_ident())
        simulate_batch(quick + slow, threads=2, on_result=on_result)

    _, err = finishes(batch)
    assert isinstance(err, KeyboardInterrupt), err
    assert sorted(got) == [0, 1]
