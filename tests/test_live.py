"""The live session (softtip_pin.sim.live): requests checked whole, changes at a step boundary, the physics
they change checked against closed forms, the bumpless controller switch, the push, pause, reset, failure."""

import math
import time

import numpy as np
import pytest

from softtip_pin.exceptions import ParameterError
from softtip_pin.sim import kernel
from softtip_pin.sim.live import PUSH_DURATION, LiveSession, check_request
from softtip_pin.sim.realtime import RealTimeRunner
from softtip_pin.sim.scenario import PAPER, SCENARIOS

BACKENDS = ["python"] + (["kernel"] if kernel.available() else [])
KERNEL = "kernel" if kernel.available() else "python"


@pytest.fixture(scope="module")
def fields():
    return LiveSession(PAPER, "nominal", backend="python").fields


@pytest.mark.parametrize("body, field", [
    ({"f_n_des": 1.5, "kv": -1.0}, "kv"),  # one bad value spoils the whole request
    ({"f_n_des": "1.5"}, "f_n_des"),
    ({"f_n_des": math.nan}, "f_n_des"),
    ({"f_n_des": 0.0}, "f_n_des"),
    ({"f_n_des": True}, "f_n_des"),
    ({"surface_tilt": 1.0}, "surface_tilt"),
    ({"young_modulus": 10.0}, "young_modulus"),
    ({"controller": "pid"}, "controller"),
    ({"pause": 1}, "pause"),
    ({"reset": False}, "reset"),
    ({"push": [0, 0]}, "push"),
    ({"push": [0, 0, -100]}, "push"),
    ({"push": [0, "a", 1]}, "push"),
    ({"speed": 0.0}, "speed"),
    ({"gravity": 0}, "gravity"),
    ({}, "body"),
    ([1, 2], "body"),
])
def test_a_bad_request_names_its_field(fields, body, field):
    with pytest.raises(ParameterError) as e:
        check_request(body, fields)
    assert e.value.name == field
    assert field in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("body, message", [
    ({"bogus": 1}, "unknown field 'bogus'; known: f_n_des, f_t_des, surface_tilt"),
    ({"f_n_des": "abc"}, "f_n_des must be a number in [0.1, 3] N (got 'abc')"),
    ({"f_n_des": None}, "f_n_des must be a number"),
    ({"f_n_des": True}, "f_n_des must be a number"),
    ({"f_n_des": math.inf}, "f_n_des must be a finite number"),
    ({"f_n_des": 9}, "f_n_des = 9 is out of range: expected [0.1, 3] N"),
    ({"f_n_des": 10 ** 399}, "f_n_des = a 400-digit integer is out of range: expected [0.1, 3] N"),
    ({"young_modulus": -10 ** 399}, "young_modulus = a 400-digit integer is out of range"),
    ({"kv": 10 ** 399}, "kv = a 400-digit integer is out of range"),
    ({"push": [0, 0, 10 ** 399]}, "push = [0, 0, 1000000000"),
    ({"push": [0, 0, 1e308]}, "expected a force of at most 20 N"),
    ({"push": "down"}, "push must be [fx, fy, fz], three numbers in N"),
    ({"controller": ["x"]}, "controller must be one of mifrenn"),
    ({"pause": 1}, "pause must be true or false (got 1)"),
    ({"reset": False}, "reset must be true"),
    ([], "the body must be a JSON object with one or more of f_n_des"),
])
def test_a_bad_request_says_what_to_send(fields, body, message):
    """One sentence: the field, what it must be, and the value refused (shown short: an integer of 400
    digits by its length), never "(unknown field) is out of range" nor an OverflowError."""
    with pytest.raises(ParameterError) as e:
        check_request(body, fields)
    assert message in str(e.value)
    assert len(str(e.value)) < 300


def _hostile(rng, depth=0):
    kinds = ["int", "bigint", "float", "str", "bool", "none", "list", "dict", "inf"]
    kind = kinds[rng.integers(len(kinds) - (2 if depth > 3 else 0))]
    if kind == "int":
        return int(rng.integers(-10 ** 6, 10 ** 6))
    if kind == "bigint":
        return int(rng.choice([-1, 1])) * 10 ** int(rng.integers(15, 4000))
    if kind == "float":
        return float(rng.choice([0.5, -1e300, 1e-320, 2.0, 1e308]))
    if kind == "inf":
        return float(rng.choice([math.inf, -math.inf, math.nan]))
    if kind == "str":
        return str(rng.choice(["", "abc", "1.5", "mifrenn", "x" * 5000]))
    if kind == "bool":
        return bool(rng.integers(2))
    if kind == "none":
        return None
    if kind == "list":
        return [_hostile(rng, depth + 1) for _ in range(int(rng.integers(0, 5)))]
    return {str(rng.integers(9)): _hostile(rng, depth + 1) for _ in range(int(rng.integers(0, 3)))}


def test_any_value_for_any_field_is_accepted_or_refused_in_words(fields):
    """Every number from outside is checked for its type and range where it enters: 3000 hostile values
    (integers of up to 4000 digits, inf, NaN, nesting, strings, wrong types) give a change or a
    ParameterError, never another exception; an accepted number is a finite float inside its range."""
    rng = np.random.default_rng(27)
    names = list(fields) + ["bogus"]
    for _ in range(3000):
        name = names[rng.integers(len(names))]
        value = _hostile(rng)
        try:
            out = check_request({name: value}, fields)
        except ParameterError as e:
            assert e.name == name and len(str(e)) < 400
            continue
        f = fields[name]
        if f.kind == "number":
            assert math.isfinite(out[name]) and f.low <= out[name] <= f.high
        elif f.kind == "vector":
            assert all(math.isfinite(x) for x in out[name]) and math.hypot(*out[name]) <= 20.0


def test_nothing_of_a_bad_request_is_applied():
    s = LiveSession(PAPER, "nominal", backend=KERNEL)
    s.step(10)
    with pytest.raises(ParameterError):
        s.request({"f_n_des": 2.0, "surface_tilt": 0.1, "ki": 1e9})
    s.step(600)
    ki0 = PAPER.prepared()[0].gains.ki_n
    assert s.params["f_n_des"] == 1.0 and s.params["surface_tilt"] == 0.0 and s.params["ki"] == ki0
    assert s.controller.setpoints.f_n == 1.0 and s.changes == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_change_takes_effect_at_the_next_step_boundary(backend):
    """Queued by request(), applied before the next chunk's first step: its first logged row shows it."""
    s = LiveSession(PAPER, "nominal", backend=backend)
    ch = s.step(600)  # past the 0.5 s ramp
    assert ch.rec["f_n_des"][ch.n_logged - 1] == 1.0
    s.request({"f_n_des": 1.7, "f_t_des": -0.2})
    assert s.controller.setpoints.f_n == 1.0  # nothing until the boundary
    ch = s.step(3)
    assert list(ch.rec["f_n_des"][:3]) == [1.7] * 3 and list(ch.rec["f_t_des"][:3]) == [-0.2] * 3


def test_the_normal_set_point_is_reached():
    s = LiveSession(PAPER, "mifrenn", backend=KERNEL)
    s.step(2000)
    s.request({"f_n_des": 1.5})
    s.step(6000)
    snap = s.snapshot()
    assert abs(snap["f_n"] - 1.5) < 0.03 and snap["f_n_des"] == 1.5 and snap["contact_state"] == "stick"


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_new_young_modulus_is_the_plant_s(backend):
    """Eq. (2)'s normal part N = E pi p^2 holds at every sample: with the new E after the change, not the old."""
    s = LiveSession(PAPER, "nominal", backend=backend)
    s.step(300)
    s.request({"young_modulus": 4e5})
    ch = s.step(200)
    p, N = ch.rec["p"][: ch.n_logged], ch.rec["f_n"][: ch.n_logged]
    assert np.all(p > 0)
    np.testing.assert_allclose(N, 4e5 * math.pi * p ** 2, rtol=1e-9)
    assert not np.allclose(N, 1e5 * math.pi * p ** 2, rtol=0.1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_new_tilt_and_height_move_the_plane(backend):
    s = LiveSession(PAPER, "nominal", backend=backend)
    s.step(300)
    s.request({"surface_tilt": 0.1, "surface_height": 0.001})
    ch = s.step(300)
    snap = s.snapshot()
    n = np.array(snap["surface"]["normal"])
    np.testing.assert_allclose(n, [-math.sin(0.1), 0.0, math.cos(0.1)], atol=1e-15)
    s0 = np.array(snap["surface"]["point"])
    assert s0[2] == pytest.approx(0.001)
    i = ch.n_logged - 1
    o4, o5 = ch.rec["o4"][i], ch.rec["o5"][i]
    assert abs(n @ (o5 - s0)) < 1e-12  # the contact point on the new plane
    assert ch.rec["p"][i] == pytest.approx(s.scenario.tip.radius - n @ (o4 - s0), abs=1e-12)


def test_the_oracle_knows_the_new_plane():
    s = LiveSession(PAPER, "oracle", backend=KERNEL)
    s.step(1000)
    s.request({"surface_tilt": 0.2})
    s.step(4000)
    snap = s.snapshot()
    # the oracle splits along the true plane: what it measures is the truth
    assert abs(snap["f_n_meas"] - snap["f_n"]) < 1e-3 and abs(snap["f_n"] - 1.0) < 0.01
    np.testing.assert_allclose(s.controller.n_hat, [-math.sin(0.2), 0, math.cos(0.2)], atol=1e-15)


def test_gains_reach_the_compiled_controller():
    s = LiveSession(PAPER, "nominal", backend=KERNEL)
    s.step(100)
    s.request({"kv": 2.5, "ki": 0.0})
    s.step(1)
    s.loop.sync_controller()
    I_n = s.controller.I_n
    s.step(500)
    s.loop.sync_controller()
    assert s.controller.gains.kv == 2.5 and s.controller.gains.ki_n == 0.0
    # ki = 0: the integral stops counting in the command (it still integrates, not commanded)
    rec = s.controller.record()
    assert rec["F_cmd"] == pytest.approx(s.controller.setpoints.f_n + 0.5 * rec["e_n"], abs=1e-12)
    assert s.controller.I_n != I_n


def _torque_steps(sc, old, new, backend, carry=True, warm=3000):
    """|tau(k) - tau(k - 1)| at the 4 samples before the switch and at the switch's own sample."""
    s = LiveSession(sc, old, backend=backend)
    s.step(warm)
    taus = []
    for _ in range(5):
        s.step(1)
        taus.append(np.array(s._last["tau"]))
    if carry:
        s.request({"controller": new})
    else:  # the switch without the carry: fresh integrators
        s.loop.sync_controller()
        t_touch = s.controller._t_touch
        c = s._make_controller(new)
        s.loop.use_controller(c)
        c._t_touch = t_touch
        s.loop.apply_force_state()
        s.controller, s.params["controller"] = c, new
    s.step(1)
    taus.append(np.array(s._last["tau"]))
    assert s.snapshot()["controller"] == new
    steps = np.linalg.norm(np.diff(taus, axis=0), axis=1)
    return steps[-1], steps[:-1].max(), np.linalg.norm(taus[-1])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("old, new", [("mifrenn", "nominal"), ("nominal", "oracle"), ("oracle", "adaptive")])
def test_a_controller_switch_is_bumpless(backend, old, new):
    """On the tilted plane (where the integrators hold the direction errors) the torque barely steps."""
    warm = 3000 if backend == "kernel" else 1200
    sc = SCENARIOS["tilt"]
    bump, before, tau = _torque_steps(sc, old, new, backend, warm=warm)
    raw, _, _ = _torque_steps(sc, old, new, backend, carry=False, warm=warm)
    assert bump < 5e-3 * tau  # under 0.5 % of the torque (|tau| ~ 5.6 N m; without the carry up to 3 %)
    assert bump < 0.1 * raw, (bump, raw)
    assert before < 1e-2  # the steady torque before the switch


def test_switching_to_damping_drops_only_the_force_command():
    s = LiveSession(PAPER, "nominal", backend=KERNEL)
    s.step(2000)
    s.request({"controller": "damping"})
    s.step(1)
    assert not s.controller.force_loop and s.controller.I_n == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_push_presses_then_ends(backend):
    """3 N down on the tip for 0.2 s: the tip sinks (it rings: a soft spring under the arm's mass), then the
    push ends and the force loop brings N back to its set-point."""
    s = LiveSession(PAPER, "nominal", backend=backend)
    s.step(1500)
    before = s.snapshot()["f_n"]
    s.request({"push": [0.0, 0.0, -3.0]})
    during = []
    for _ in range(19):
        s.step(10)
        during.append(s.snapshot())
    assert all(d["pushing"] for d in during)
    assert max(d["f_n"] for d in during) > before + 2.0  # pressed harder into the plane
    for _ in range(2):
        s.step(10)
    assert not s.snapshot()["pushing"] and s.t > 1.5 + PUSH_DURATION
    tau_ext = s.loop.state.tau_ext if backend == "kernel" else s.loop.tau_ext
    assert tau_ext is None
    if backend == "kernel":
        s.step(4000)
        assert abs(s.snapshot()["f_n"] - 1.0) < 0.02


def test_a_failure_stops_the_session_until_a_reset():
    s = LiveSession(PAPER, "damping", backend=KERNEL)
    s.step(100)
    s.request({"young_modulus": 2e4, "push": [0.0, 0.0, -20.0]})  # 21 N on 20 kPa: p = 18 mm > r
    for _ in range(30):
        s.step(10)
    snap = s.snapshot()
    assert snap["error"] and "t = " in snap["error"]
    t = s.t
    assert s.step(10) is None and s.t == t
    s.request({"reset": True, "young_modulus": 1e5})
    s.step(5)
    assert s.snapshot()["error"] is None and s.t == pytest.approx(0.005) and s.epoch == 2


def test_the_charts_keep_ten_seconds_at_the_chart_period():
    s = LiveSession(PAPER, "nominal", backend=KERNEL)
    for _ in range(120):
        s.step(100)
    seq, pts = s.chart_since(0)
    t = np.array([p[0] for p in pts])
    assert t[-1] == pytest.approx(11.99) and t[-1] - t[0] >= 10.0
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)
    seq2, new = s.chart_since(seq)
    assert seq2 == seq and new == []


def test_the_pacing_thread_keeps_time_pauses_and_resets():
    """Not a speed target: the thread must follow the wall clock, stop when paused and restart on reset."""
    s = LiveSession(PAPER, "mifrenn", backend=KERNEL)
    r = RealTimeRunner(s).start()
    try:
        time.sleep(1.0)
        t0, w0 = s.t, time.perf_counter()
        time.sleep(2.0)
        rate = (s.t - t0) / (time.perf_counter() - w0)
        assert s.t > t0 and rate < 1.25  # load-proof: paced, never ahead of the wall clock (load only slows it)
        assert r.timing(2.0)["steps"] > 0
        s.request({"speed": 3.0})
        time.sleep(1.5)
        assert s.params["speed"] == 3.0 and r.realtime_factor() < 3.75  # load-proof: at most 3x the wall clock
        s.request({"pause": True})
        time.sleep(0.3)
        t_p = s.t
        time.sleep(0.5)
        assert s.t == t_p and s.paused and r.realtime_factor() == 0.0
        s.request({"pause": False, "reset": True})
        time.sleep(0.5)
        assert s.epoch == 2 and 0.0 < s.t < 2.5
    finally:
        r.stop()
    assert not r.alive and r.failure is None
