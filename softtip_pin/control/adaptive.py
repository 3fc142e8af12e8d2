r"""The two controllers that learn the contact geometry: ``adaptive`` (two parameters) and ``mifrenn``.

Both are the shared law of :mod:`softtip_pin.control.controllers` with the *learned* plane and lever:

.. math::

    \hat j_n = J_{O_4}^\top \hat n,\qquad
    \hat a = \hat t_1^\top\big(J_{O_4} + \hat d\,[\hat n]_\times J_\omega\big),\qquad
    (\hat f_n, \hat f_t) = (\hat n\cdot F,\ \hat t_1\cdot F),\ F = R\,f_{\text{wrist}},

so with the right plane they regulate the true N and T, and the rolling row they push with is
the one whose residual :math:`\hat a\dot q` the learning drives to zero
(:mod:`softtip_pin.control.contact_id`). Why this is enough: at a static equilibrium with gravity
compensated, :math:`J^\top W_c = \hat j_n F + \hat a\Lambda` and the planar :math:`J` is square, so
the contact wrench :math:`W_c` *equals* the commanded one. Its force part is then
:math:`F\hat n + \Lambda\hat t_1`, i.e. N = F and T = Λ when :math:`\hat n = n`, whatever the law;
the torque row (:math:`-\hat d\Lambda`) only selects the rolling posture the tip settles in
(docs/mifrenn.md derives it for both laws). The unknowns that matter are the plane's normal and,
for the posture, the lever; the law, E and the tip axis do not enter.

``adaptive``: :math:`\theta = (\hat\psi, \hat\delta)` constant, the descent of the rolling residual.
``mifrenn``: the same two quantities as the outputs of a MISO MiFRENN pair over
:math:`(\hat\theta, \|F\|)`, knowledge-initialised, with the same residual, rate and bound.
"""

from __future__ import annotations

import math

import numpy as np

from .._linalg import cross3, dot, mv, norm2, skew, tmv
from ..physics.contact import signed_angle
from ..robot.model import Arm
from .contact_id import (
    MiFRENNSettings,
    nominal_lever,
    plane_from_angle,
    rolling_residual,
    slide_normal,
    sliding_residual,
)
from .controllers import ForceController
from .mifrenn import MiFRENN

__all__ = ["GeometryLearningController", "AdaptiveController", "MiFRENNController", "ForceVelocityController"]


class GeometryLearningController(ForceController):
    """The shared part: the learned plane and lever, the residual, the directions; subclasses store θ."""

    name = "geometry"

    def __init__(self, arm: Arm, settings: MiFRENNSettings | None = None, **kw) -> None:
        self.settings = settings if settings is not None else MiFRENNSettings()
        super().__init__(arm, **kw)

    def reset(self, arm, q0, v0) -> None:
        """Clear the integrators and set the geometry estimate to the knowledge."""
        super().reset(arm, q0, v0)
        if not hasattr(self, "_n0"):  # the assumed plane, kept: n_hat / t1_hat become the learned one
            self._n0, self._t10 = self.n_hat.copy(), self.t1_hat.copy()
        self._v4 = np.zeros(3)
        self._w_b = 0.0
        self._eps = 0.0
        self._eta = 0.0
        self._hold: float | None = None
        self._m_hold = 0.0
        self._p_hat: float | None = None  # the nominal depth at the last sliding step
        self._path = 0.0  # the path input: the tip centre's travel along the estimated tangent, in contact [m]
        self._travel = 0.0  # the identifying motion learned from: sum of |s_psi| dt rolling, |v_c| dt sliding [m]
        self._rejected = 0.0  # the normal motion rejected as no plane within the bound explains it [m]
        self._p_roll: float | None = None  # the nominal depth at the last rolling sample
        self._omega = np.zeros(3)
        self._F = np.zeros(3)
        self._slide_mu = math.nan  # the friction the last accepted slide measured
        self.reset_estimate()
        self._apply(*self.estimate(np.zeros(len(self.settings.inputs))))

    # --- what a subclass provides --------------------------------------------------------
    def reset_estimate(self) -> None:
        """Set θ to the knowledge."""
        raise NotImplementedError

    def estimate(self, x: np.ndarray) -> tuple[float, float]:
        """``(psi_hat, delta_hat)`` at the input x."""
        raise NotImplementedError

    def step_estimate(self, x: np.ndarray, eps: float, s: tuple[float, float], fraction: float | None = None) -> float:
        """One bounded descent step on ½ε²; returns the rate used.

        The requested rate is the settings' ``rate``, or, given ``fraction``, the normalised rate that
        removes that fraction of the residual at x (both learners alike: docs/mifrenn.md §8).
        """
        raise NotImplementedError

    # --- the shared part -----------------------------------------------------------------------
    def _apply(self, psi: float, delta: float) -> None:
        self._psi, self._delta = psi, delta
        self.n_hat, self.t1_hat = plane_from_angle(self._n0, self._t10, psi)
        self.t2_hat = cross3(self.n_hat, self.t1_hat)
        self._t1_nskew = tmv(skew(self.n_hat), self.t1_hat)
        self._d_hat = self.nominal.radius * (1.0 + delta)

    def inputs(self, u: np.ndarray, sensors) -> np.ndarray:
        """The network's inputs (``settings.inputs``), from the encoders and the wrist sensor only.

        ``angle``: the contact angle of the tip axis against the assumed normal [rad]; ``force``: the
        measured force magnitude [N]; ``path``: the tip centre's travel along the estimated tangent while
        in contact since the start, ∫ t̂1·v_O4 dt [m] (where along the surface the contact is,
        docs/mifrenn.md §8).
        """
        out = []
        for name in self.settings.inputs:
            if name == "angle":
                out.append(signed_angle(u, self._n0, self.b_hat))
            elif name == "force":
                f = sensors.force
                # |f| written out: numpy's 3-vector dot goes through OpenBLAS, whose rounding depends on the CPU
                out.append(math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]))
            else:
                out.append(self._path)
        return np.array(out)

    def directions(self, t, q, v, sensors, J, u):
        """The learned plane and lever (module docstring); keeps the velocities the residual needs."""
        v4 = mv(J[:3], v)  # the rigid-model velocity of O4 (encoders only)
        if self.in_contact:  # the path: its step along the tangent estimated at the last instant
            t1 = self.t1_hat
            self._path += self._dt * (t1[0] * v4[0] + t1[1] * v4[1] + t1[2] * v4[2])
        x = self._x = self.inputs(u, sensors)
        # the tip's angle against the assumed normal: the posture hold's, whatever the inputs are
        self._theta_hat = x[0] if self.settings.inputs[0] == "angle" else signed_angle(u, self._n0, self.b_hat)
        self._apply(*self.estimate(x))
        # the rigid-model velocities the residual needs (encoders only)
        self._v4 = v4
        self._jw_b = tmv(J[3:], self.b_hat)  # the generalized direction of a moment about b
        self._w_b = dot(self._jw_b, v)
        self._omega = mv(J[3:], v)
        a = tmv(J[:3], self.t1_hat) + self._d_hat * tmv(J[3:], self._t1_nskew)
        return tmv(J[:3], self.n_hat), a

    def __call__(self, t, q, v, sensors):
        """The shared law plus the posture hold about the bend axis."""
        tau = super().__call__(t, q, v, sensors)
        self._m_hold = 0.0
        established = self.in_contact and self.f_n_meas >= self.settings.learn_force * self.setpoints.f_n
        if not established:
            self._hold = None  # re-armed at every (re)touchdown: a bounce does not leave a stale posture
        elif not math.isnan(self.targets[1]):  # not while the base class explores
            # the rolling posture is free in the force task (the contact's force part does not depend
            # on it) and the law's rolling moment drifts it: hold the tip's orientation from the moment
            # the contact is established
            theta = self._theta_hat
            if self._hold is None:
                self._hold = theta
            self._m_hold = self.settings.posture_gain * (self._hold - theta)
            tau = tau + self._m_hold * self._jw_b
        return tau

    def measure(self, sensors, R):
        """The base split, keeping the wrist force in world axes (the slide's measurement needs it)."""
        self._F = mv(R, sensors.force)
        return super().measure(sensors, R)

    def learn(self, t, q, sensors, e_n, e_t, F, Lam, j_n, a, J, u, dt) -> None:
        """One bounded step: on the slide's normal where the tip slides, else on the rolling residual where it rolls."""
        eps, s_psi, s_delta = rolling_residual(self.n_hat, self.t1_hat, self.nominal.radius, self._delta,
                                               self._v4, self._w_b)
        self._eps = eps
        st = self.settings
        self._eta = 0.0
        # the depth's rate from the measured force through the nominal stiffness (eq. 2's inverse)
        p_hat = math.sqrt(max(self.f_n_meas, 0.0) / (math.pi * st.young_modulus))
        pdot_hat = (p_hat - self._p_roll) / dt if self._p_roll is not None and dt > 0.0 else 0.0
        self._p_roll = p_hat
        if not st.learn:
            return
        if (st.slide_identify or not self.rolling_learning) and self.learn_slide(pdot_hat, dt):
            return
        if not self.rolling_learning:
            return
        speed = norm2(s_psi, s_delta)
        # learn only from samples where the tip rolls: contact established, well inside a nominal
        # friction cone, and a residual that a plane within the user's bound explains (else it is a slip)
        if (speed < st.min_speed or self.f_n_meas < st.learn_force * self.setpoints.f_n
                or abs(self.f_t_meas) > st.friction * self.f_n_meas):
            return
        if abs(eps) > math.tan(st.normal_prior_bound) * speed:
            self._rejected += abs(s_psi) * dt  # motion no plane within the bound explains (normal_identified's why)
            return
        self._eta = self.step_estimate(self._x, eps, (s_psi, s_delta))
        self._travel += abs(s_psi) * dt

    rolling_learning = True
    """Learn from the rolling residual (force-velocity: no, the slide's normal only)."""

    def learn_slide(self, pdot_hat: float, dt: float) -> bool:
        r"""Where the tip slides, one step of ψ̂ towards the Yoshikawa–Sudou normal; True when it was a slide.

        The contact point's velocity along the surface, from the encoders and the rigid model,
        :math:`v_c = v_{O_4} + \dot{\hat p}\,\hat n - \hat d\,\omega\times\hat n` (the tip centre's
        velocity less the pressing and the rolling), is a slide when it is faster than ``slide_speed`` and
        ``slide_ratio`` × the depth's rate (no press explains it), the wrist force is past the learning gate,
        and the friction it measures opposes the motion (Coulomb: μ > 0). Then
        :func:`~softtip_pin.control.contact_id.slide_normal` measures n, its angle :math:`\psi_m` about
        the bend axis, and the learner removes ``dt / slide_time`` of :math:`\hat\psi - \psi_m`
        (:meth:`step_estimate`, sensitivity (1, 0)). docs/mifrenn.md §10.
        """
        st = self.settings
        self._slide_mu = math.nan
        n = self.n_hat
        w = self._omega
        d = self._d_hat
        wxn = (w[1] * n[2] - w[2] * n[1], w[2] * n[0] - w[0] * n[2], w[0] * n[1] - w[1] * n[0])
        v4 = self._v4
        vc = np.array([v4[0] + pdot_hat * n[0] - d * wxn[0], v4[1] + pdot_hat * n[1] - d * wxn[1],
                       v4[2] + pdot_hat * n[2] - d * wxn[2]])
        speed = math.sqrt(vc[0] * vc[0] + vc[1] * vc[1] + vc[2] * vc[2])
        F = self._F
        f_abs = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        # the force gate against the current (ramped) target: the slide's direction needs a force, not the full
        # one, and the first press slides from the start of the ramp past atan(mu)
        if (speed < max(st.slide_speed, st.slide_ratio * abs(pdot_hat))
                or f_abs < st.learn_force * self.targets[0]):
            return False
        n_m, mu = slide_normal(F, vc)
        if not mu > 0.0:  # the friction does not oppose the motion: not a Coulomb slide
            return False
        self._slide_mu = mu
        n0, t10 = self._n0, self._t10
        psi_m = math.atan2(n_m[0] * t10[0] + n_m[1] * t10[1] + n_m[2] * t10[2],
                           n_m[0] * n0[0] + n_m[1] * n0[1] + n_m[2] * n0[2])
        eps = self._psi - psi_m
        self._eps = eps
        self._eta = self.step_estimate(self._x, eps, (1.0, 0.0), fraction=dt / st.slide_time)
        self._travel += speed * dt
        return True

    def plane_uncertainty(self) -> float:
        """How far the learned normal may still be from the true one [rad] (the cone hold's u).

        ``normal_prior_bound`` before any learning, falling linearly to 0 as the learning sees
        ``learn_travel`` of identifying motion (pressing in along the normal, sliding along the surface).
        """
        st = self.settings
        return st.normal_prior_bound * max(0.0, 1.0 - self._travel / st.learn_travel)

    def normal_identified(self) -> bool:
        """True once the learner has seen ``learn_travel`` of identifying motion (the cone hold released)."""
        return self._travel >= self.settings.learn_travel

    def tangent_target(self, f_d: float, l_d: float) -> float:
        r"""The tangential set-point held inside the cone of the worst-case prior until the plane is learned.

        A plane within u of the learned one (:meth:`plane_uncertainty`) with friction at least the
        nominal :math:`\hat\mu` (``friction``) keeps a force at angle α from the learned normal inside
        its cone iff :math:`|\alpha| + u \le \arctan\hat\mu`; so :math:`|\lambda| \le f_d
        \tan(\max(0, \arctan\hat\mu - u))` (docs/mifrenn.md §9). ``normal_prior_bound = 0``: no hold.
        """
        st = self.settings
        if st.normal_prior_bound <= 0.0:
            return l_d
        margin = math.atan(st.friction) - self.plane_uncertainty()
        k = math.tan(margin) * f_d if margin > 0.0 else 0.0
        return min(max(l_d, -k), k)

    def learn_sliding(self, t, q, sensors, e_n, F, Lam, J, u, dt) -> None:
        """While exploring: one bounded descent step on the sliding residual n̂·v_O4 (contact_id.sliding_residual).

        Gates: the same force gate as rolling, a tangential speed past ``min_speed`` (no speed, no
        direction) and a residual a turn of the plane can explain (|ε| ≤ consistency·|s|).
        """
        st = self.settings
        self._eta = 0.0
        if not (st.learn and st.slide_learning):
            return
        # the depth's rate from the measured force through the nominal stiffness (eq. 2's inverse)
        p_hat = math.sqrt(max(self.f_n_meas, 0.0) / (math.pi * st.young_modulus))
        pdot_hat = (p_hat - self._p_hat) / dt if self._p_hat is not None and dt > 0.0 else 0.0
        self._p_hat = p_hat
        eps, s_psi = sliding_residual(self.n_hat, self.t1_hat, self._v4)
        eps = eps + pdot_hat  # n . v_O4 = -pdot: what is left is the normal's error
        self._eps = eps
        # moving at half the commanded speed at least: slower, the residual's noise (the depth's rate, the
        # rolling start) outweighs the normal's error, which it only sees in proportion to the speed
        v_cmd = abs(self.setpoints.slide_velocity(t - self._t_touch))
        if (abs(s_psi) < max(st.min_speed, 0.5 * v_cmd) or abs(eps) > st.consistency * abs(s_psi)
                or self.f_n_meas < st.learn_force * self.setpoints.f_n):
            return
        # the normalised step that removes dt / slide_time of the residual at x a period (both learners alike)
        self._eta = self.step_estimate(self._x, eps, (s_psi, 0.0), fraction=dt / st.slide_time)

    def record(self) -> dict:
        """The base signals plus the geometry estimate, the residual and the rate used."""
        out = super().record()
        out.update(psi_hat=self._psi, d_hat=self._d_hat, rolling_residual=self._eps, rate_used=self._eta,
                   posture_moment=self._m_hold, learned_travel=self._travel, rejected_travel=self._rejected,
                   slide_friction=self._slide_mu)
        return out


class AdaptiveController(GeometryLearningController):
    r"""The two-parameter adaptive baseline: constant :math:`(\hat\psi, \hat\delta)`, the same law and bound.

    :math:`\theta \leftarrow \Pi(\theta - \eta\,\varepsilon\,s)`, :math:`\eta = \min(\eta_{req},\
    \text{safety}\cdot 2/\|s\|^2)`, Π the box :math:`|\theta_i| \le` ``psi_max``.
    """

    name = "adaptive"

    def reset_estimate(self) -> None:
        """Set the estimate to the knowledge."""
        st = self.settings
        f_d = self.setpoints.f_n
        self._theta = np.array([0.0, -st.knowledge * nominal_lever(f_d, 0.0, st.young_modulus) / self.nominal.radius])
        np.clip(self._theta, -st.psi_max, st.psi_max, out=self._theta)

    def estimate(self, x):
        """The current estimate at input x."""
        return float(self._theta[0]), float(self._theta[1])

    def step_estimate(self, x, eps, s, fraction=None) -> float:
        """One bounded descent step; returns the rate used."""
        st = self.settings
        ss = s[0] * s[0] + s[1] * s[1]
        rate = st.rate if fraction is None else fraction / ss
        eta = min(rate, st.rate_safety * 2.0 / ss) if st.clip else rate
        self._theta[0] -= eta * eps * s[0]
        self._theta[1] -= eta * eps * s[1]
        np.clip(self._theta, -st.psi_max, st.psi_max, out=self._theta)
        return eta


class MiFRENNController(GeometryLearningController):
    r"""The paper's scheme, rebuilt: a MISO MiFRENN pair estimates the plane angle and the lever.

    :math:`(\hat\psi, \hat\delta) = \beta\,\bar\phi(\hat\theta, \|F\|)`; knowledge-initialised
    consequents (:meth:`MiFRENNSettings.build`); self-tuned by :meth:`MiFRENN.descend` on the
    rolling residual with the bound :math:`2/(\|s\|^2\|\bar\phi\|^2)`.
    """

    name = "mifrenn"

    def __init__(self, arm: Arm, settings: MiFRENNSettings | None = None, network: MiFRENN | None = None,
                 **kw) -> None:
        self._network0 = network.copy() if network is not None else None
        super().__init__(arm, settings, **kw)

    def reset_estimate(self) -> None:
        """Set the estimate to the knowledge."""
        if self._network0 is None:
            self._network0 = self.settings.build(self.nominal.radius, self.setpoints.f_n)
        self.network = self._network0.copy()

    @property
    def network0(self) -> MiFRENN:
        """The knowledge-initialised network (a copy is tuned in each rollout)."""
        return self._network0

    def estimate(self, x):
        """The current estimate at input x."""
        y = self.network(x)
        return float(y[0]), float(y[1])

    def step_estimate(self, x, eps, s, fraction=None) -> float:
        """One bounded descent step; returns the rate used."""
        rate = self.settings.rate if fraction is None else self.network.normalized_rate(x, s, fraction)
        return self.network.descend(x, eps, s, rate, clip=self.settings.clip)

    def record(self) -> dict:
        """The base signals plus the geometry estimate, the residual and the rate used."""
        out = super().record()
        out["beta"] = self.network.beta.reshape(-1).copy()
        return out


class ForceVelocityController(AdaptiveController):
    r"""The field's baseline: the Yoshikawa–Sudou force–velocity normal feeding the same force loop.

    While the tip slides, :math:`\hat n \propto f - (f\cdot\hat v)\hat v`
    (:func:`~softtip_pin.control.contact_id.slide_normal`, :meth:`learn_slide`), filtered over ``slide_time``;
    while it does not (v ≈ 0, or rolling), it **holds the last estimate**, the prior (the assumed plane) before
    the first slide. No rolling residual; the lever stays at the prior; the same shared law, posture hold and cone
    hold as ``adaptive`` (docs/controllers.md).
    """

    name = "force-velocity"
    rolling_learning = False
