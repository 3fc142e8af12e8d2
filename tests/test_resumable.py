"""The closed loop stepped in chunks gives the same bits as one run (both backends).

A live session (``softtip live``) steps the loop a few steps at a time with its state carried between
calls (kernel: ``LoopState`` in loop.hpp; Python: :class:`softtip_pin.sim.simulate.PythonLoop`). N calls of
k steps, then the final sample, must be the very rollout ``simulate`` makes in one call: the tangential
mode and slip direction, the sensor's filter, sample clock and noise stream, the held torque and
set-points and the controller's integrators and network all carried over.
"""

import math

import numpy as np
import pytest

from softtip_pin.control.factory import make_controller
from softtip_pin.physics.plant import Plant
from softtip_pin.sim import kernel
from softtip_pin.sim.rollout import ARRAY_FIELDS
from softtip_pin.sim.scenario import PAPER, SCENARIOS
from softtip_pin.sim.simulate import simulate, start_loop

BACKENDS = ["python"] + (["kernel"] if kernel.available() else [])


def _setup(name: str, controller: str):
    sc, arm, _ = SCENARIOS[name].prepared()
    plant = Plant(arm, sc.tip, sc.surface())
    kw = dict(gains=sc.gains, setpoints=sc.setpoints, nominal=sc.nominal)
    if controller in ("mifrenn", "adaptive"):
        kw["settings"] = sc.mifrenn
    return sc, arm, plant, lambda: make_controller(controller, arm, plant, **kw)


class Recorder:
    """A Python controller (called back by the kernel) with signals held between its instants."""

    def __init__(self, inner):
        self.inner = inner

    def reset(self, arm, q0, v0):
        self.inner.reset(arm, q0, v0)

    def __call__(self, t, q, v, sensors):
        return self.inner(t, q, v, sensors)

    def record(self):
        return self.inner.record()

    @property
    def targets(self):
        return self.inner.targets


def _equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f"
                                              else a == b))


def _chunked(loop, sizes):
    """The chunks' logged rows, concatenated, then the final sample."""
    recs, ints = [], []
    for n in [*sizes, 0]:
        ch = loop.advance(n, final=n == 0)
        assert ch.ok, ch.message
        recs.append({k: v[:ch.n_logged].copy() for k, v in ch.rec.items()})
        ints.append({k: v[:ch.n_logged].copy() for k, v in ch.internals.items()})
    rec = {k: np.concatenate([r[k] for r in recs]) for k in recs[0]}
    keys = set().union(*ints)
    # a signal a chunk did not log yet (the tangent loop's before touchdown) is NaN there, as in one run
    internals = {k: np.concatenate([i[k] if k in i else np.full(len(r["t"]), np.nan)
                                    for i, r in zip(ints, recs, strict=True)]) for k in keys}
    return rec, internals


CASES = [  # (scenario, controller, control period [s], wrap in a Python controller)
    ("paper", "mifrenn", None, False),
    ("noisy", "adaptive", None, False),  # the sensor's noise stream and low-pass across calls
    ("explore", "nominal", 2e-3, False),  # rolling then slipping: the mode and slip direction carried
    ("touchdown", "oracle", 2e-3, True),  # free flight, then contact; a callback held between instants
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name, controller, period, wrapped", CASES)
def test_chunks_give_the_bits_of_one_run(backend, name, controller, period, wrapped):
    sc, arm, plant, make = _setup(name, controller)
    duration = 0.6 if backend == "python" else 2.0
    n = int(round(duration / sc.dt))
    q0, v0 = sc.initial_state(arm)
    one = make()
    ref = simulate(arm, sc.tip, sc.surface(), Recorder(one) if wrapped else one, q0, v0, duration, sc.dt,
                   plant=plant, control_period=period, sensor=sc.sensor, backend=backend)
    other = make()
    loop = start_loop(arm, plant, Recorder(other) if wrapped else other, q0, v0, sc.dt, control_period=period,
                      sensor=sc.sensor, backend=backend)
    # odd sizes: chunk ends fall between control instants and between sensor samples
    sizes = [1, 2, 7, 33, 1] + [37] * ((n - 44) // 37)
    sizes.append(n - sum(sizes))
    assert sizes[-1] >= 0
    rec, internals = _chunked(loop, sizes)
    loop.sync_controller()
    for f in ARRAY_FIELDS:
        assert _equal(rec[f], getattr(ref, f)), f
    assert sorted(internals) == sorted(ref.internals)
    for key, val in ref.internals.items():
        assert _equal(internals[key], val), key
    pieces = loop.extra_pieces if backend == "python" else loop.state.extra_pieces
    assert pieces == ref.meta["extra_pieces"]
    # the controller's own state ends where one run leaves it
    assert one.I_n == other.I_n and one.I_t == other.I_t
    if controller == "mifrenn":
        assert np.array_equal(one.network.beta, other.network.beta)
    if name == "explore":
        assert ref.slip.any() and (ref.contact & ~ref.slip).any()
    if name == "touchdown":
        assert not ref.contact[0] and ref.contact[-1]


@pytest.mark.parametrize("backend", BACKENDS)
def test_log_every_counts_samples_across_calls(backend):
    sc, arm, plant, make = _setup("paper", "nominal")
    q0, v0 = sc.initial_state(arm)
    ref = simulate(arm, sc.tip, sc.surface(), make(), q0, v0, 0.2, sc.dt, plant=plant, backend=backend, log_every=3)
    loop = start_loop(arm, plant, make(), q0, v0, sc.dt, backend=backend, log_every=3)
    rec, _ = _chunked(loop, [5, 1, 4, 90, 100])
    assert np.array_equal(rec["t"], ref.t) and np.array_equal(rec["q"], ref.q)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_failure_leaves_the_loop_where_it_stopped(backend):
    """A push that drives the tip through the surface: the chunk says so and the loop stays there."""
    sc, arm, plant, make = _setup("paper", "damping")
    q0, v0 = sc.initial_state(arm)
    loop = start_loop(arm, plant, make(), q0, v0, sc.dt, backend=backend)
    assert loop.advance(10).ok
    import pinocchio as pin

    data = arm.model.createData()
    J = pin.computeFrameJacobian(arm.model, data, loop.q, arm.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    loop.set_external(J.T @ np.array([0.0, 0.0, -2000.0]))  # 2 kN down on the tip
    ch = loop.advance(2000)
    assert not ch.ok and ch.status in ("through", "diverged", "nonfinite"), ch.status
    assert "t = " in ch.message
    assert 10 <= loop.k < 2010 and math.isclose(loop.t, loop.k * sc.dt)


def test_the_sensor_noise_is_one_stream():
    """numpy draws a (a + b, 6) block as an (a, 6) block then a (b, 6) one: what the chunks rely on."""
    g1, g2 = np.random.default_rng(3), np.random.default_rng(3)
    whole = g1.standard_normal((50, 6))
    parts = np.vstack([g2.standard_normal((7, 6)), g2.standard_normal((1, 6)), g2.standard_normal((42, 6))])
    assert np.array_equal(whole, parts)


def test_paper_scenario_setup_is_the_one_run_scenario_uses():
    sc, arm, plant, make = _setup("paper", "mifrenn")
    assert sc.q0 is not None and PAPER.name == sc.name
