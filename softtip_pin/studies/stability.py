r"""The stability domain, measured two ways that need no proof (MODEL.md §3).

**Spectral radius of the sampled-data loop at its equilibrium.** The closed loop advances by
one control period T through the map :math:`x_{k+1} = \Phi(x_k)` with the state

.. math:: x = (q,\ \dot q,\ w,\ I_n,\ I_t)

(w the wrist reading the controller will use next: the sensor's one-period delay). Φ is what
:func:`~softtip_pin.simulate` does in one rolling step: the controller's torque from
:math:`(q,\dot q,w,I)`, the plant's Heun step with the mode held at stick, the sensor's sample of
the true wrench at the step's start. The equilibrium :math:`x^*` is where a rollout of
``settle`` seconds ends; the controller's learned geometry is then frozen (at the equilibrium the
tip does not move, the rolling residual and its gradient are zero, so the learned parameters are
neutral: they add eigenvalues 1 and nothing else). The Jacobian :math:`\partial\Phi/\partial x`
is taken by central differences. Two more directions are neutral by symmetry and are removed
(the quotient by an invariant subspace N keeps the other eigenvalues:
:math:`\rho = \max|\mathrm{eig}(N_\perp^\top \Phi_x N_\perp)|`): sliding the whole equilibrium
along the plane (the tip can rest anywhere on it), and, without integral action (ki = 0), the
integrator states. ρ < 1: locally asymptotically stable.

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

from ..exceptions import SofttipError
from ..physics.plant import STICK, Plant
from ..physics.sensors import Sensors, true_wrench
from ..sim.scenario import Scenario, run_scenario
from .metrics import summarize

__all__ = ["period_map", "fd_jacobian", "spectral_radius", "basin_radius", "POSE_STEP", "PENETRATION_STEP"]

POSE_STEP = 0.5  # [rad] the contact-angle perturbation at s = 1
PENETRATION_STEP = 0.002  # [m] the penetration perturbation at s = 1 (about 2.5 N more at 100 kPa)


class _Map:
    """Φ for one plant and one (frozen) controller at a time after the ramp."""

    def __init__(self, plant: Plant, ctrl, t: float, T: float) -> None:
        self.plant, self.ctrl, self.t, self.T = plant, ctrl, t, T
        self.nq, self.nv = plant.model.nq, plant.nv
        self.sensors = Sensors()
        self._w = np.zeros(6)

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
        w_next = self._w.copy()
        q2, v2 = q + T * v, v + T * a1  # Heun, as simulate (the arm's configuration space is a vector space)
        a2 = pl.evaluate(q2, v2, tau, STICK).qdd
        q_next = q + 0.5 * T * (v + v2)
        v_next = v + 0.5 * T * (a1 + a2)
        return np.concatenate([q_next, v_next, w_next, [c.I_n, c.I_t]])


def _equilibrium(scenario: Scenario, controller: str, arm, settle: float):
    """Run ``settle`` seconds; return (rollout, controller, plant, x*) with the learning frozen."""
    from ..control.factory import make_controller
    from ..sim.simulate import simulate

    scenario, arm, _ = scenario.prepared(arm)  # the robot's tip, start pose by IK and gains from the model
    plant = Plant(arm, scenario.tip, scenario.surface())
    kw = dict(gains=scenario.gains, setpoints=scenario.setpoints, nominal=scenario.nominal)
    if controller in ("mifrenn", "adaptive"):
        kw["settings"] = scenario.mifrenn
    ctrl = make_controller(controller, arm, plant, **kw)
    q0, v0 = scenario.initial_state(arm)
    T = scenario.control_period
    r = simulate(arm, scenario.tip, scenario.surface(), ctrl, q0, v0, settle, T, plant=plant,
                 control_period=T, meta={"scenario": scenario.as_dict()})
    if hasattr(ctrl, "settings") and controller in ("mifrenn", "adaptive"):
        ctrl.settings = replace(ctrl.settings, learn=False)
    x = np.concatenate([r.q[-1], r.v[-1], r.wrench[-1], [ctrl.I_n, ctrl.I_t]])
    return r, ctrl, plant, x


def period_map(scenario: Scenario, controller: str, arm, settle: float = 5.0):
    """``(Phi, x_star, rollout)``: the one-period map with the controller frozen after ``settle`` s."""
    r, ctrl, plant, x = _equilibrium(scenario, controller, arm, settle)
    return _Map(plant, ctrl, float(r.t[-1]) + scenario.control_period, scenario.control_period), x, r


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


def spectral_radius(scenario: Scenario, controller: str = "mifrenn", arm=None, settle: float = 5.0,
                    h: float = 1e-7, settle_kv: float | None = 1.0, neutral_tol: float = 1e-5) -> dict:
    """ρ of the linearised one-period map at the equilibrium (module docstring), with what it rests on.

    The equilibrium does not depend on Kv (q̇ = 0 there), so it is found with ``settle_kv`` (a
    well-damped run from the scenario's start) and the map is linearised with the scenario's own
    Kv: ρ then measures the equilibrium's local stability even where the start does not reach it
    (that is the basin's job). Eigenvalues within ``neutral_tol`` of 1 beyond the symmetric ones
    are further equilibria (a family of rolling postures): they are counted (``n_neutral``) and
    left out of ``rho``; ``rho_full`` keeps everything.
    """
    from ..robot.model import load_arm

    arm = arm or load_arm()
    scenario, arm, _ = scenario.prepared(arm)  # gains from the model where the scenario leaves them None
    kv = scenario.gains.kv
    settle_sc = scenario if settle_kv is None else scenario.with_(**{"gains.kv": float(settle_kv)})
    phi, x, r = period_map(settle_sc, controller, arm, settle)
    phi.ctrl.gains = replace(phi.ctrl.gains, kv=kv)
    s = summarize(r)
    out = {"settled": bool(s.get("converged")), "success": bool(r.success), "settling": s.get("settling"),
           "final_e_n": s.get("final_e_n"), "final_e_t": s.get("final_e_t")}
    if not r.success or not bool(r.contact[-1]) or bool(r.slip[-1]):
        out.update(rho=math.nan, equilibrium=False, why=r.message if not r.success else "not rolling at the end")
        return out
    Jm = fd_jacobian(phi, x, h)
    N = _neutral_basis(phi, x, scenario.gains.ki_n == 0.0 and scenario.gains.ki_t == 0.0)
    # the orthogonal complement of N
    U, _, _ = np.linalg.svd(N, full_matrices=True)
    Np = U[:, N.shape[1]:]
    eig = np.linalg.eigvals(Np.T @ Jm @ Np)
    eig_full = np.linalg.eigvals(Jm)
    neutral = np.abs(eig - 1.0) < neutral_tol
    rest = np.abs(eig[~neutral])
    drift = float(np.linalg.norm(phi(x) - x))  # how far x* is from a fixed point
    out.update(rho=float(rest.max()) if rest.size else math.nan, rho_full=float(np.max(np.abs(eig_full))),
               n_neutral=int(neutral.sum()), equilibrium=True, fixed_point_residual=drift)
    return out


def _start(scenario: Scenario, s: float, theta_star: float, p_star: float) -> Scenario:
    r = scenario.tip.radius
    # the contact angle opens towards the base (-), where the arm keeps its reach
    # q0=None: the start pose is solved again (IK) for the perturbed angle and depth
    return scenario.with_(q0=None, theta_p0=theta_star - s * POSE_STEP, z0=r - (p_star + s * PENETRATION_STEP),
                          **{"setpoints.ramp": 0.0})


def basin_radius(scenario: Scenario, controller: str = "mifrenn", arm=None, settle: float = 5.0,
                 duration: float = 3.0, iterations: int = 5, settle_kv: float | None = 1.0) -> dict:
    """The largest start perturbation s ∈ [0, 1] (× (POSE_STEP, PENETRATION_STEP)) that still converges.

    The equilibrium (its contact angle and penetration) comes from a rollout with ``settle_kv``, as
    for :func:`spectral_radius`; the starts are then run with the scenario's own Kv. s = 0 is a start
    at rest at the equilibrium's posture, with the integrators empty and the learning at its knowledge.
    """
    from ..robot.model import load_arm

    arm = arm or load_arm()
    scenario, arm, _ = scenario.prepared(arm)  # gains from the model where the scenario leaves them None
    ref_sc = scenario if settle_kv is None else scenario.with_(**{"gains.kv": float(settle_kv)})
    ref = run_scenario(ref_sc.with_(duration=settle), controller, arm=arm)
    if not (ref.success and summarize(ref).get("converged")):
        return {"basin": math.nan, "equilibrium": False, "why": ref.message if not ref.success else "no convergence"}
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
        return {"basin": 1.0, "equilibrium": True, "theta_star": theta_star, "p_star": p_star}
    lo, hi = 0.0, 1.0
    if not ok(0.0):
        return {"basin": 0.0, "equilibrium": True, "theta_star": theta_star, "p_star": p_star}
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return {"basin": lo, "equilibrium": True, "theta_star": theta_star, "p_star": p_star}


MEASURES = ("spectral", "basin")


def _cell(args: tuple) -> dict:
    """One grid cell of :func:`run_grid` (run in a worker)."""
    scenario, controller, measure, w, kv, settle = args
    from .sweep import _arm

    sc = scenario.with_(**{"mifrenn.knowledge": float(w), "gains.kv": float(kv)})
    fn = spectral_radius if measure == "spectral" else basin_radius
    out = fn(sc, controller, _arm(sc), settle=settle)
    out.update(knowledge=float(w), kv=float(kv), controller=controller, measure=measure)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def run_grid(scenario, controller: str, measure: str, knowledge, kv, settle: float = 5.0,
             processes: int = 2, progress=None) -> list[dict]:
    """Every cell of knowledge × Kv for one measure, in ``processes`` workers (at most 2 by default)."""
    from .sweep import check_cells

    knowledge, kv = list(knowledge), list(kv)
    check_cells(knowledge, kv)
    cells = [(scenario, controller, measure, w, k, settle) for w in knowledge for k in kv]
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
