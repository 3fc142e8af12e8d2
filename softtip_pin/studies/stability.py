r"""The stability domain, measured two ways that need no proof (docs/controllers.md).

**Spectral radius of the sampled-data loop at its equilibrium.** The closed loop advances by
one control period T through the map :math:`x_{k+1} = \Phi(x_k)` with the state

.. math:: x = (q,\ \dot q,\ w,\ I_n,\ I_t)

(w the wrist reading the controller will use next: the sensor's one-period delay, and with a
low-pass the filter's state: :math:`w_{k+1} = w_k + \alpha(f_{\text{true},k} + b - w_k)`, α = 1
without a filter, b the sensor's bias; its noise is left out, the map is the mean loop). Φ is what
:func:`~softtip_pin.simulate` does in one rolling step: the controller's torque from
:math:`(q,\dot q,w,I)`, the plant's Heun step with the mode held at stick, the sensor's sample of
the true wrench at the step's start. The sensor must sample once a control period. The equilibrium
:math:`x^*` is where a rollout of ``settle`` seconds ends; the controller's learned geometry is then
frozen (at the equilibrium the tip does not move, the rolling residual and its gradient are zero, so
the learned parameters are neutral: they add eigenvalues 1 and nothing else). The Jacobian
:math:`\partial\Phi/\partial x` is taken by central differences. Two more directions are neutral by
symmetry and are removed (the quotient by an invariant subspace N keeps the other eigenvalues:
:math:`\rho = \max|\mathrm{eig}(N_\perp^\top \Phi_x N_\perp)|`): sliding the whole equilibrium along
the plane (the tip can rest anywhere on it), and, without integral action (ki = 0), the integrator
states. ρ < 1: locally asymptotically stable.

What a cell can say instead of ρ: **no equilibrium** (``equilibrium = False`` and ``why``): the settle
run diverged or was refused, it ends off the surface or slipping, or its end is not at rest
(``max_speed``, the largest joint speed, above ``rest_speed``; ``fixed_point_residual``
:math:`\|\Phi(x^*) - x^*\|_\infty` is recorded in every cell that has an x*).

**Basin of attraction.** From rest at the equilibrium's posture perturbed by
:math:`s\cdot(\Delta\theta, \Delta p)` (pose: the contact angle; force: the penetration), with the
learning active from its knowledge and the set-points held (no ramp), does the rollout converge
(both errors inside 2 % of f_d over its last 0.5 s)? The basin radius is the largest s in
[0, 1] that does, by bisection (it assumes the converging set along the ray is an interval).
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from ..control.factory import LEARNERS
from ..exceptions import SofttipError
from ..physics.plant import STICK, Plant
from ..physics.sensors import Sensors, SensorState, true_wrench
from ..sim.scenario import Scenario, run_scenario
from .metrics import summarize
from .priors import PRIORS, prior_scenario

__all__ = ["period_map", "fd_jacobian", "spectral_radius", "neutral_eigenvalues", "prior_scenario", "PRIORS",
           "basin_radius", "POSE_STEP", "PENETRATION_STEP", "PUSH", "MIN_PUSH", "BASIN_STARTS"]

POSE_STEP = 0.5  # [rad] the contact-angle perturbation at s = 1
PENETRATION_STEP = 0.002  # [m] the penetration perturbation at s = 1 (about 2.5 N more at 100 kPa)


class _Map:
    """Φ for one plant and one (frozen) controller at a time after the ramp."""

    def __init__(self, plant: Plant, ctrl, t: float, T: float, alpha: float = 1.0, bias=None) -> None:
        self.plant, self.ctrl, self.t, self.T = plant, ctrl, t, T
        self.nq, self.nv = plant.model.nq, plant.nv
        self.sensors = Sensors()
        self._w = np.zeros(6)
        self.alpha = float(alpha)  # the sensor's low-pass (1: none) and its bias, SensorState's
        self.bias = np.zeros(6) if bias is None else np.asarray(bias, float)

    def split(self, x: np.ndarray):
        nq, nv = self.nq, self.nv
        return x[:nq], x[nq:nq + nv], x[nq + nv:nq + nv + 6], x[-2], x[-1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        q, v, w, I_n, I_t = self.split(x)
        c, pl, T = self.ctrl, self.plant, self.T
        c.I_n, c.I_t, c._t_last = float(I_n), float(I_t), self.t - T
        self.sensors._set(w, self.t - T)
        qr, vr = q.copy(), v.copy()
        tau = np.array(c(self.t, qr, vr, self.sensors), dtype=float)
        ev = pl.evaluate(q, v, tau, STICK)
        a1 = ev.qdd.copy()
        o4 = ev.o4.copy()
        o5 = o4 - (pl.r - ev.p) * pl.n
        true_wrench(pl.data.oMf[pl.fid].rotation, ev.force.copy(), ev.torque.copy(), pl.T, ev.lam.copy(),
                    o5 - o4, self._w)
        # the sensor's sample (SensorState.sample without noise): y += alpha (true + bias - y)
        w_next = w + self.alpha * (self._w + self.bias - w) if self.alpha != 1.0 else self._w + self.bias
        q2, v2 = q + T * v, v + T * a1  # Heun, as simulate (the arm's configuration space is a vector space)
        a2 = pl.evaluate(q2, v2, tau, STICK).qdd
        q_next = q + 0.5 * T * (v + v2)
        v_next = v + 0.5 * T * (a1 + a2)
        return np.concatenate([q_next, v_next, w_next, [c.I_n, c.I_t]])


def _equilibrium_run(scenario: Scenario, controller: str, arm, settle: float):
    """The equilibrium's rollout, not run: ``(BatchRun, controller)`` (the scenario fitted to ``arm``)."""
    from ..control.factory import make_controller
    from ..sim.batch import BatchRun

    scenario, arm, _ = scenario.prepared(arm)  # the robot's tip, start pose by IK and gains from the model
    plant = Plant(arm, scenario.tip, scenario.surface())
    kw = dict(gains=scenario.gains, setpoints=scenario.setpoints, nominal=scenario.nominal)
    if controller in LEARNERS:
        kw["settings"] = scenario.mifrenn
    ctrl = make_controller(controller, arm, plant, **kw)
    q0, v0 = scenario.initial_state(arm)
    T = scenario.control_period
    sensor = scenario.sensor
    if abs(1.0 / sensor.rate - T) > 1e-9 * T:
        raise SofttipError(f"the sensor samples at {sensor.rate:g} Hz, not once a control period "
                           f"({1 / T:g} Hz): the one-period map assumes it does")
    run = BatchRun(arm, scenario.tip, plant.surface, ctrl, q0, v0, settle, T, plant=plant, control_period=T,
                   sensor=sensor, meta={"scenario": scenario.as_dict()})
    return run, ctrl


def _frozen(run, ctrl, r, controller: str):
    """After the equilibrium's rollout ``r``: the learning frozen, and ``(phi, x*)``."""
    if hasattr(ctrl, "settings") and controller in LEARNERS:
        ctrl.settings = replace(ctrl.settings, learn=False)
    T = run.control_period
    state = SensorState(run.sensor, T)  # its bias (the seeded direction simulate drew) and its filter's alpha
    # the reading as the controller got it (the filter's state, bias included)
    x = np.concatenate([r.q[-1], r.v[-1], r.wrench[-1], [ctrl.I_n, ctrl.I_t]])
    return _Map(run.plant, ctrl, float(r.t[-1]) + T, T, state.alpha, state.bias), x


def period_map(scenario: Scenario, controller: str, arm, settle: float = 5.0):
    """``(Phi, x_star, rollout)``: the one-period map with the controller frozen after ``settle`` s."""
    from ..sim.simulate import simulate

    run, ctrl = _equilibrium_run(scenario, controller, arm, settle)
    r = simulate(run.arm, run.tip, run.surface, ctrl, run.q0, run.v0, settle, run.dt, plant=run.plant,
                 control_period=run.control_period, sensor=run.sensor, meta=run.meta)
    phi, x = _frozen(run, ctrl, r, controller)
    return phi, x, r


def fd_jacobian(phi, x: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Central-difference Jacobian of a map ``phi`` at ``x`` (step ``h`` in every coordinate)."""
    n = len(x)
    Jm = np.zeros((n, n))
    for k in range(n):
        dx = np.zeros(n)
        dx[k] = h
        Jm[:, k] = (phi(x + dx) - phi(x - dx)) / (2 * h)
    return Jm


def _neutral_basis(phi: _Map, x: np.ndarray, ki_zero: bool) -> np.ndarray:
    """Columns spanning the neutral directions: the slide along the plane, and the unused integrators."""
    import pinocchio as pin

    pl = phi.plant
    q = x[:phi.nq]
    J = pin.computeFrameJacobian(pl.model, pl.data, q, pl.fid, pin.LOCAL_WORLD_ALIGNED)
    twist = np.concatenate([pl.surface.t1, np.zeros(3)])
    dq = np.linalg.lstsq(J, twist, rcond=None)[0]
    cols = [np.concatenate([dq, np.zeros(len(x) - phi.nq)])]
    if ki_zero:
        for k in (len(x) - 2, len(x) - 1):
            e = np.zeros(len(x))
            e[k] = 1.0
            cols.append(e)
    Q, _ = np.linalg.qr(np.column_stack(cols))
    return Q


def neutral_eigenvalues(eig: np.ndarray, tol: float = 1e-5) -> np.ndarray:
    """The mask of the eigenvalues counted neutral: within ``tol`` of 1 and not outside the unit circle.

    One just outside (|λ| > 1, however close to 1) is a slow instability: it is kept in ρ.
    """
    eig = np.asarray(eig)
    return (np.abs(eig - 1.0) < tol) & (np.abs(eig) <= 1.0)


def spectral_radius(scenario: Scenario, controller: str = "mifrenn", arm=None, settle: float = 5.0,
                    h: float = 1e-7, settle_kv: float | None = 1.0, neutral_tol: float = 1e-5,
                    rest_speed: float = 1e-3) -> dict:
    """ρ of the linearised one-period map at the equilibrium (module docstring), with what it rests on.

    The equilibrium does not depend on Kv (q̇ = 0 there), so it is found with ``settle_kv`` (a
    well-damped run from the scenario's start) and the map is linearised with the scenario's own
    Kv: ρ then measures the equilibrium's local stability even where the start does not reach it
    (that is the basin's job). Eigenvalues within ``neutral_tol`` of 1 beyond the symmetric ones
    are further equilibria (a family of rolling postures): those on the stable side (|λ| ≤ 1) are
    counted (``n_neutral``) and left out of ``rho``, one just outside the unit circle is kept (it is
    a slow instability, not a neutral direction); ``rho_full`` keeps everything. A settle run that
    diverges or is refused, or ends off the surface, slipping or not at rest (a joint faster than
    ``rest_speed`` [rad/s]), gives ``equilibrium = False``, ``rho`` NaN and ``why`` (module docstring).
    """
    from ..robot.model import load_arm

    arm = arm or load_arm()
    scenario, arm, _ = scenario.prepared(arm)  # gains from the model where the scenario leaves them None
    kv = scenario.gains.kv
    settle_sc = scenario if settle_kv is None else scenario.with_(**{"gains.kv": float(settle_kv)})
    try:
        phi, x, r = period_map(settle_sc, controller, arm, settle)
    except SofttipError as e:  # a start the model refuses, a settle run that raises: no equilibrium to linearise
        return {"settled": False, "success": False, "rho": math.nan, "equilibrium": False,
                "why": f"no equilibrium: {e}"}
    return _spectral_at(scenario, phi, x, r, kv, h, neutral_tol, settle, rest_speed)


def _spectral_setup(scenario: Scenario, controller: str, arm, settle: float, settle_kv: float | None):
    """:func:`spectral_radius`'s equilibrium rollout, not run: ``(scenario, kv, run, controller)``."""
    scenario, arm, _ = scenario.prepared(arm)
    kv = scenario.gains.kv
    settle_sc = scenario if settle_kv is None else scenario.with_(**{"gains.kv": float(settle_kv)})
    run, ctrl = _equilibrium_run(settle_sc, controller, arm, settle)
    return scenario, kv, run, ctrl


def _spectral_at(scenario: Scenario, phi, x, r, kv, h: float, neutral_tol: float, settle: float,
                 rest_speed: float) -> dict:
    """ρ from the equilibrium's rollout ``r`` and its map ``phi`` at ``x`` (the rest of :func:`spectral_radius`)."""
    s = summarize(r)
    out = {"settled": bool(s.get("converged")), "success": bool(r.success), "settling": s.get("settling"),
           "final_e_n": s.get("final_e_n"), "final_e_t": s.get("final_e_t")}
    if not r.success or not bool(r.contact[-1]) or bool(r.slip[-1]):
        out.update(rho=math.nan, equilibrium=False,
                   why="no equilibrium: " + (r.message if not r.success else "not rolling at the end"))
        return out
    phi.ctrl.gains = replace(phi.ctrl.gains, kv=kv)
    speed = float(np.max(np.abs(x[phi.nq:phi.nq + phi.nv])))
    try:
        drift = float(np.max(np.abs(phi(x) - x)))  # how far x* is from a fixed point
    except SofttipError as e:
        out.update(rho=math.nan, equilibrium=False, why=f"no equilibrium: the map fails at x* ({e})")
        return out
    out.update(max_speed=speed, fixed_point_residual=drift)
    if not speed <= rest_speed:
        out.update(rho=math.nan, equilibrium=False,
                   why=f"no equilibrium: not at rest after {settle:g} s (joint speed {speed:.2g} rad/s)")
        return out
    try:
        Jm = fd_jacobian(phi, x, h)
    except SofttipError as e:
        out.update(rho=math.nan, equilibrium=False, why=f"no equilibrium: the map fails near x* ({e})")
        return out
    if not np.all(np.isfinite(Jm)):
        out.update(rho=math.nan, equilibrium=False, why="no equilibrium: the map is not finite near x*")
        return out
    N = _neutral_basis(phi, x, scenario.gains.ki_n == 0.0 and scenario.gains.ki_t == 0.0)
    # the orthogonal complement of N
    U, _, _ = np.linalg.svd(N, full_matrices=True)
    Np = U[:, N.shape[1]:]
    eig = np.linalg.eigvals(Np.T @ Jm @ Np)
    eig_full = np.linalg.eigvals(Jm)
    neutral = neutral_eigenvalues(eig, neutral_tol)
    rest = np.abs(eig[~neutral])
    out.update(rho=float(rest.max()) if rest.size else math.nan, rho_full=float(np.max(np.abs(eig_full))),
               n_neutral=int(neutral.sum()), equilibrium=True)
    return out


def _start(scenario: Scenario, s: float, theta_star: float, p_star: float) -> Scenario:
    r = scenario.tip.radius
    # the contact angle opens towards the base (-), where the arm keeps its reach
    # q0=None: the start pose is solved again (IK) for the perturbed angle and depth
    return scenario.with_(q0=None, theta_p0=theta_star - s * POSE_STEP, z0=r - (p_star + s * PENETRATION_STEP),
                          **{"setpoints.ramp": 0.0})


def basin_radius(scenario: Scenario, controller: str = "mifrenn", arm=None, settle: float = 5.0,
                 duration: float = 3.0, iterations: int = 5, settle_kv: float | None = 1.0,
                 start: str = "equilibrium", backend: str | None = None) -> dict:
    """The largest perturbation s ∈ [0, 1] that still converges, of one of two families (:data:`BASIN_STARTS`).

    ``start="equilibrium"`` (default): the tip pushed by ``s · PUSH`` at the equilibrium x* that
    :func:`spectral_radius` linearises (the same settle run, Kv = 1, then the scenario's Kv), so the
    two measures answer the same question near x*: ρ < 1 if and only if small pushes converge
    (basin > 0), which tests/test_stability.py checks. The smallest push tried is :data:`MIN_PUSH`.

    ``start="rest"``: a start from rest at the equilibrium's posture perturbed by
    s · (POSE_STEP, PENETRATION_STEP), with the integrators empty and the learning at its knowledge;
    s = 0 is then not x* (its integrators must fill, its first press may slip), so this family can
    fail where x* is stable: at Kv above the sampled damping's limit in slip (docs/results.md, "Kv = 10").
    The equilibrium comes from a rollout with ``settle_kv``; the starts are run with the scenario's Kv.
    """
    from ..robot.model import load_arm

    if start not in BASIN_STARTS:
        from ..exceptions import ParameterError

        raise ParameterError("start", start, f"one of {', '.join(BASIN_STARTS)}")
    arm = arm or load_arm()
    scenario, arm, _ = scenario.prepared(arm)  # gains from the model where the scenario leaves them None
    if start == "equilibrium":
        return _basin_about_equilibrium(scenario, controller, arm, settle, duration, iterations, backend)
    ref_sc = scenario if settle_kv is None else scenario.with_(**{"gains.kv": float(settle_kv)})
    ref = run_scenario(ref_sc.with_(duration=settle), controller, arm=arm)
    if not (ref.success and summarize(ref).get("converged")):
        return {"basin": math.nan, "equilibrium": False, "start": "rest",
                "why": ref.message if not ref.success else "no convergence"}
    # the equilibrium's contact angle from the vertical (the scenario's theta_p0 convention) and penetration
    theta_star = -math.pi / 2 - float(np.sum(ref.q[-1]))  # planar: -pi/2 - q123, from the vertical
    p_star = float(ref.p[-1])

    def ok(s: float) -> bool:
        try:
            r = run_scenario(_start(scenario, s, theta_star, p_star).with_(duration=duration), controller, arm=arm)
        except SofttipError:  # a start the model refuses (out of reach, past 75 deg) is outside the basin
            return False
        return bool(r.success and summarize(r).get("converged"))

    if ok(1.0):
        return {"basin": 1.0, "equilibrium": True, "start": "rest", "theta_star": theta_star, "p_star": p_star}
    if not ok(0.0):
        return {"basin": 0.0, "equilibrium": True, "start": "rest", "theta_star": theta_star, "p_star": p_star}
    return {"basin": _bisect(ok, 0.0, 1.0, iterations), "equilibrium": True, "start": "rest",
            "theta_star": theta_star, "p_star": p_star}


def _bisect(ok, lo: float, hi: float, iterations: int) -> float:
    """The largest s found in [lo, hi] with ``ok(s)`` (``ok(lo)`` true, ``ok(hi)`` false): ``iterations`` halvings."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


PUSH = 0.02
"""[N·s] the tip impulse at s = 1 of the basin about the equilibrium (20 N over a 1 ms period: on the
shipped arm about 5 cm/s of the tip and +1 N of normal force at its peak), half into the surface and half
along its tangent: a force and a pose perturbation at once."""

MIN_PUSH = 1e-3
"""The smallest s the basin about the equilibrium tries: a push of 20 µN·s, so that an unstable
equilibrium is left at once rather than by rounding alone (s = 0 would test x* itself)."""

BASIN_STARTS = ("equilibrium", "rest")
"""The basin's perturbation families: ``equilibrium`` (default) pushes the tip at the equilibrium x* of
the spectral map, the whole state (integrators, learned geometry, sensor) as the settle run left it;
``rest`` starts from rest at a perturbed posture with the integrators empty and the learning at its
knowledge (the start a user makes, which also crosses the transient of the first press)."""


def _pushed(scenario: Scenario, controller: str, arm, settle: float, kv: float, s: float, duration: float,
            backend: str | None = None) -> dict | bool | None:
    """The forces after a tip push ``s · PUSH`` at the equilibrium: ``{"t", "e_n", "e_t", "f_n", "f_t"}`` arrays.

    None: there is no equilibrium (the settle run does not end at rest rolling); False: the loop failed
    (diverged, went through the surface). The settle run (``scenario``'s Kv replaced by 1, as the
    spectral map's) ends at x*; the equilibrium tests are the spectral map's (in rolling contact, at
    rest). Then, in the same loop: Kv, the push ``J_tipᵀ F`` over one control period with
    ``|F| T = s · PUSH`` along (−n + t1)/√2, and ``duration`` s more.
    """
    from ..sim.simulate import start_loop

    run, ctrl = _equilibrium_run(scenario.with_(**{"gains.kv": 1.0}), controller, arm, settle)
    T, dt = run.control_period, run.dt
    every = int(round(T / dt))
    loop = start_loop(run.arm, run.plant, ctrl, run.q0, run.v0, dt, control_period=T, sensor=run.sensor,
                      backend=backend)
    first = loop.advance(int(round(settle / dt)))
    rec = {k: a[:first.n_logged] for k, a in first.rec.items()}
    if not first.ok or not first.n_logged or not bool(rec["contact"][-1]) or bool(rec["slip"][-1]) or \
            not float(np.max(np.abs(loop.v))) <= 1e-3:
        return None
    ctrl.gains = replace(ctrl.gains, kv=float(kv))
    loop.apply_gains()
    n = run.plant.surface.normal_at(rec["o4"][-1])
    t1 = run.plant.surface.tangents(n)[0]
    F = (s * PUSH / T) * (t1 - n) / math.sqrt(2.0)
    loop.set_external(run.arm.tip_jacobian(loop.q)[:3].T @ F)
    pushed = loop.advance(every)
    loop.set_external(None)
    if not pushed.ok:
        return False
    rest = loop.advance(int(round(duration / dt)), final=True)
    if not rest.ok:
        return False
    rec = {k: a[:rest.n_logged] for k, a in rest.rec.items()}
    f_n = np.where(rec["contact"], rec["f_n"], 0.0)
    f_t = np.where(rec["contact"], rec["f_t"], 0.0)
    return {"t": rec["t"] - rec["t"][0], "f_n": f_n, "f_t": f_t, "e_n": rec["f_n_des"] - f_n,
            "e_t": rec["f_t_des"] - f_t, "f_d": float(np.nanmax(rec["f_n_des"]))}


def _returns(trial: dict, ref: dict) -> bool:
    """Did a pushed loop come back.

    Both force errors inside 2 % of f_d over the last 0.5 s, and its distance from the unpushed loop (the
    same x*, no push: what x* does alone) not growing from the window 0.5–1 s after the push to the last
    0.5 s. The band alone would pass a slow instability (ρ = 1.001) for seconds; the distance from the
    unpushed loop removes x*'s own residual drift, so it decides.
    """
    from .metrics import BAND

    t = trial["t"]
    tail, early = t >= t[-1] - 0.5, (t >= 0.5) & (t < 1.0)
    in_band = float(np.max(np.maximum(np.abs(trial["e_n"]), np.abs(trial["e_t"]))[tail])) <= BAND * trial["f_d"]
    d = np.maximum(np.abs(trial["f_n"] - ref["f_n"]), np.abs(trial["f_t"] - ref["f_t"]))
    return bool(in_band and np.max(d[tail]) <= np.max(d[early]))


def _basin_about_equilibrium(scenario: Scenario, controller: str, arm, settle: float, duration: float,
                             iterations: int, backend: str | None = None) -> dict:
    """:func:`basin_radius` with ``start="equilibrium"``."""
    kv = scenario.gains.kv

    def run(s: float):
        try:
            return _pushed(scenario, controller, arm, settle, kv, s, duration, backend)
        except SofttipError:
            return False

    ref = run(0.0)
    if ref is None:
        return {"basin": math.nan, "equilibrium": False, "start": "equilibrium",
                "why": f"no equilibrium: the settle run does not rest rolling after {settle:g} s"}
    base = {"equilibrium": True, "start": "equilibrium", "push": PUSH}
    if ref is False:  # x* alone does not hold (rounding grows): unstable
        return {"basin": 0.0, **base}

    def ok(s: float) -> bool:
        trial = run(s)
        return isinstance(trial, dict) and _returns(trial, ref)

    if not ok(MIN_PUSH):
        return {"basin": 0.0, **base}
    if ok(1.0):
        return {"basin": 1.0, **base}
    return {"basin": _bisect(ok, MIN_PUSH, 1.0, iterations), **base}


MEASURES = ("spectral", "basin")

def _cell(args: tuple) -> dict:
    """One grid cell of :func:`run_grid` (run in a worker)."""
    scenario, controller, measure, w, kv, settle, axis, *rest = args
    from .sweep import _arm

    sc = prior_scenario(scenario, axis, w).with_(**{"gains.kv": float(kv)})
    kw = {} if measure == "spectral" else {"start": rest[0] if rest else "equilibrium"}
    fn = spectral_radius if measure == "spectral" else basin_radius
    try:
        out = fn(sc, controller, _arm(sc), settle=settle, **kw)
    except SofttipError as e:  # a cell the model refuses (a start out of reach): marked, the grid goes on
        out = {"rho" if measure == "spectral" else "basin": math.nan, "equilibrium": False,
               "why": f"no equilibrium: {e}"}
    out.update(knowledge=float(w), kv=float(kv), controller=controller, measure=measure, prior=axis)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def _spectral_grid_on_threads(cells: list[tuple], threads: int, progress=None) -> list[dict]:
    """The spectral cells with their equilibrium rollouts on the kernel's threads (simulate_batch).

    Each cell's rollout is the one :func:`spectral_radius` runs (the same bits); its Jacobian is taken
    in this thread as soon as the rollout ends, while the other rollouts run.
    """
    from ..sim.batch import simulate_batch
    from .sweep import _arm

    rows: list = [None] * len(cells)
    setups: list = []

    def runs():
        for ci, (scenario, controller, _, w, k, settle, axis, *_) in enumerate(cells):
            sc = prior_scenario(scenario, axis, w).with_(**{"gains.kv": float(k)})
            try:
                prepared, kv, run, ctrl = _spectral_setup(sc, controller, _arm(sc), settle, 1.0)
            except SofttipError as e:  # a start the model refuses, a sensor off the control period: marked
                finish(ci, {"rho": math.nan, "equilibrium": False, "why": f"no equilibrium: {e}"})
                continue
            setups.append((ci, prepared, kv, run, ctrl, controller, settle))
            yield run

    done = [0]

    def finish(ci: int, out: dict) -> None:
        _, controller, _, w, k, _, axis, *_ = cells[ci]
        out.update(knowledge=float(w), kv=float(k), controller=controller, measure="spectral", prior=axis)
        rows[ci] = {key: (None if isinstance(v, float) and not math.isfinite(v) else v) for key, v in out.items()}
        done[0] += 1
        if progress:
            progress(done[0], len(cells), rows[ci])

    def on_result(i: int, r) -> None:
        ci, prepared, kv, run, ctrl, controller, settle = setups[i]
        phi, x = _frozen(run, ctrl, r, controller) if len(r) else (None, None)  # a failed one: no map
        finish(ci, _spectral_at(prepared, phi, x, r, kv, 1e-7, 1e-5, settle, 1e-3))
        setups[i] = None

    simulate_batch(runs(), threads=threads, on_result=on_result, keep=False)
    return rows


def _basin_grid_on_threads(cells: list[tuple], threads: int, progress=None, duration: float = 3.0,
                           iterations: int = 5) -> list[dict]:
    """The basin cells in lockstep, each round's rollouts on the kernel's threads (simulate_batch).

    :func:`basin_radius`'s decisions exactly (the same rollouts, the same bisection), one round at a time
    over all the cells still searching: their references, then s = 1, then s = 0, then ``iterations``
    bisection steps.
    """
    from ..sim.batch import simulate_batch
    from ..sim.scenario import scenario_run
    from .sweep import _arm

    n = len(cells)
    state: list[dict] = []
    refused: dict[int, str] = {}
    for i, (scenario, controller, _, w, k, settle, axis, *_) in enumerate(cells):
        sc = prior_scenario(scenario, axis, w).with_(**{"gains.kv": float(k)})
        arm = _arm(sc)
        try:
            sc, arm, _ = sc.prepared(arm)
        except SofttipError as e:  # a start the model refuses: marked, the grid goes on
            refused[i] = f"no equilibrium: {e}"
        state.append({"sc": sc, "arm": arm, "controller": controller, "w": w, "k": k, "settle": settle,
                      "prior": axis})

    def converged(r) -> bool:
        return bool(r.success and summarize(r).get("converged"))

    def round_of(jobs: list[tuple[int, object]]) -> dict[int, object]:
        """{cell: rollout} of one scenario a cell (None where the start is refused)."""
        runs, owners, out = [], [], {}
        for i, sc in jobs:
            try:
                runs.append(scenario_run(sc, state[i]["controller"], arm=state[i]["arm"]))
                owners.append(i)
            except SofttipError:  # a start the model refuses (out of reach, past 75 deg): outside the basin
                out[i] = None
        simulate_batch(runs, threads=threads, keep=False, on_result=lambda j, r: out.__setitem__(owners[j], r))
        return out

    done = [0]
    rows: list = [None] * n

    def finish(i: int, result: dict) -> None:
        st = state[i]
        result.update(knowledge=float(st["w"]), kv=float(st["k"]), controller=st["controller"], measure="basin",
                      prior=st["prior"])
        rows[i] = {key: (None if isinstance(v, float) and not math.isfinite(v) else v) for key, v in result.items()}
        done[0] += 1
        if progress:
            progress(done[0], n, rows[i])

    for i, why in refused.items():
        finish(i, {"basin": math.nan, "equilibrium": False, "why": why})
    refs = round_of([(i, st["sc"].with_(**{"gains.kv": 1.0}).with_(duration=st["settle"]))
                     for i, st in enumerate(state) if i not in refused])
    active = []
    for i, st in enumerate(state):
        if i in refused:
            continue
        ref = refs[i]
        if ref is None or not converged(ref):
            why = "no convergence" if ref is not None and ref.success else (ref.message if ref else "refused")
            finish(i, {"basin": math.nan, "equilibrium": False, "why": why})
            continue
        st["theta_star"] = -math.pi / 2 - float(np.sum(ref.q[-1]))
        st["p_star"] = float(ref.p[-1])
        st["lo"], st["hi"] = 0.0, 1.0
        active.append(i)

    def trial(ids: list[int], s_of) -> dict[int, bool]:
        got = round_of([(i, _start(state[i]["sc"], s_of(i), state[i]["theta_star"], state[i]["p_star"])
                         .with_(duration=duration)) for i in ids])
        return {i: got[i] is not None and converged(got[i]) for i in ids}

    def eq(i: int, basin: float) -> dict:
        return {"basin": basin, "equilibrium": True, "start": "rest", "theta_star": state[i]["theta_star"],
                "p_star": state[i]["p_star"]}

    ok1 = trial(active, lambda i: 1.0)
    for i in [i for i in active if ok1[i]]:
        finish(i, eq(i, 1.0))
    active = [i for i in active if not ok1[i]]
    ok0 = trial(active, lambda i: 0.0)
    for i in [i for i in active if not ok0[i]]:
        finish(i, eq(i, 0.0))
    active = [i for i in active if ok0[i]]
    for _ in range(iterations):
        mids = {i: 0.5 * (state[i]["lo"] + state[i]["hi"]) for i in active}
        res = trial(active, mids.__getitem__)
        for i in active:
            state[i]["lo" if res[i] else "hi"] = mids[i]
    for i in active:
        finish(i, eq(i, state[i]["lo"]))
    return rows


def run_grid(scenario, controller: str, measure: str, knowledge, kv, settle: float = 5.0,
             processes: int = 2, progress=None, prior: str = "lever", backend: str = "auto",
             basin_start: str = "equilibrium") -> list[dict]:
    """Every cell of knowledge × Kv for one measure, in ``processes`` workers or threads (at most 2 by default).

    ``knowledge`` are the values on the ``prior`` axis (:data:`PRIORS`); each row keeps it as
    ``knowledge`` and the axis as ``prior``. ``basin_start``: the basin's family (:data:`BASIN_STARTS`).

    ``backend="auto"``: the spectral map of a built-in controller runs its equilibrium rollouts on the
    kernel's threads (:func:`~softtip_pin.sim.batch.simulate_batch`, ``processes`` threads) and its
    Jacobians in this process; the basin map from rest runs its cells' bisections in lockstep, each
    round's rollouts on the threads (the basin about the equilibrium pushes a running loop, so its cells
    run in the pool). ``"processes"`` always uses the pool (as any other controller does).
    """
    if basin_start not in BASIN_STARTS:
        from ..exceptions import ParameterError

        raise ParameterError("basin start", basin_start, f"one of {', '.join(BASIN_STARTS)}")
    from ..sim import kernel
    from .sweep import BUILT_IN, _arm, check_cells

    if prior not in PRIORS:
        from ..exceptions import ParameterError

        raise ParameterError("prior axis", prior, f"one of {', '.join(PRIORS)}")
    knowledge, kv = list(knowledge), list(kv)
    check_cells(knowledge, kv)
    cells = [(scenario, controller, measure, w, k, settle, prior, basin_start) for w in knowledge for k in kv]
    if (backend == "auto" and measure == "spectral" and controller in BUILT_IN and cells and kernel.available()
            and not kernel.unsupported_reason(_arm(scenario))):
        return _spectral_grid_on_threads(cells, max(1, processes), progress)
    if (backend == "auto" and measure == "basin" and basin_start == "rest" and controller in BUILT_IN and cells
            and kernel.available() and not kernel.unsupported_reason(_arm(scenario))):
        return _basin_grid_on_threads(cells, max(1, processes), progress)
    if processes <= 1:
        rows = []
        for c in cells:
            rows.append(_cell(c))
            if progress:
                progress(len(rows), len(cells), rows[-1])
        return rows
    with ProcessPoolExecutor(max_workers=processes) as pool:
        rows = []
        for row in pool.map(_cell, cells):
            rows.append(row)
            if progress:
                progress(len(rows), len(cells), row)
    return rows
