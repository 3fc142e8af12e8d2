r"""Identifying the contact geometry from what a controller really has: encoders and rigid kinematics.

What a force controller needs and does not know (MODEL.md §3) is the plane's normal
:math:`n` (for the split of the wrist reading into N and T, and for the direction it pushes)
and the contact point's offset from the tip centre, :math:`O_5 - O_4 = -d\,n` with the rolling
lever :math:`d = r - p` (for the rolling row). Both are in one kinematic fact that holds for
every contact law: **while the tip rolls, its material point at O5 is still**,

.. math::

    v_{O_5} = v_{O_4} + \omega\times(O_5 - O_4) = v_{O_4} - d\,\omega\times n, \qquad
    t_1\cdot v_{O_5} = t_1\cdot v_{O_4} - d\,(b\cdot\omega) = 0,

(:math:`t_1 = b\times n`, so :math:`t_1\cdot(\omega\times n) = b\cdot\omega`): O4's velocity and the
tip's angular velocity, both from the encoders and the rigid model, constrain the tangent. The
estimate is a rotation :math:`\hat\psi` of the assumed plane about the bend axis :math:`b` and a
relative lever correction :math:`\hat\delta`:

.. math::

    \hat n = \cos\hat\psi\,n_0 + \sin\hat\psi\,t_{1,0},\quad
    \hat t_1 = \cos\hat\psi\,t_{1,0} - \sin\hat\psi\,n_0,\quad
    \hat d = \hat r\,(1+\hat\delta),

and the **rolling residual** is the estimated rolling row applied to the measured joint velocity,

.. math::

    \varepsilon = \hat a\,\dot q = \hat t_1\cdot v_{O_4} - \hat d\,(b\cdot\omega)
    \quad [\mathrm{m/s}],\qquad
    s = \Big(\frac{\partial\varepsilon}{\partial\hat\psi}, \frac{\partial\varepsilon}{\partial\hat\delta}\Big)
      = \big(-\hat n\cdot v_{O_4},\ -\hat r\,(b\cdot\omega)\big).

The data identify both: pressing in (:math:`v_{O_4} = -\dot p\,n`, ω = 0) gives the normal;
rolling at constant depth (:math:`v_{O_4} = d\,(b\cdot\omega)\,t_1`) gives :math:`d\cos(\hat\psi-\psi)`.
The normal part :math:`n\cdot v_{O_4} = -\dot p` never enters ε, so the law, E and the depth do not
bias it; a slip (the material point moves) does, which is why learning pauses while the
controller explores by sliding.

**Learning law** (gradient descent on :math:`\tfrac12\varepsilon^2`, one step per control period):
:math:`\theta \leftarrow \Pi(\theta - \eta\,\varepsilon\,s)` with the rate clipped to
``rate_safety`` × :math:`2/\|s\|^2` (for the network, :math:`2/(\|s\|^2\|\bar\phi\|^2)`): the
first-order residual after the step is :math:`(1-\eta\|s\|^2)\varepsilon`, which shrinks iff the
rate is under that bound. :math:`\|s\|` is a speed, so the bound binds in the fast transients.

**Knowledge** (a prior from nominal geometry, never the simulated law): the assumed plane
(:math:`\hat\psi_0 = 0`) and the lever of a nominal soft tip, :math:`\hat d_0 = \hat r - w\,\hat p(f,\theta)`
with :math:`\hat p = \sqrt{f\cos\theta/(\pi\hat E)}` from the nominal modulus (the inverse of eq. 2;
w = 0 the rigid tip, w = 1 the nominal soft tip, w < 0 a wrong belief).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .._validate import check_range
from ..exceptions import ParameterError
from .mifrenn import MiFRENN

__all__ = ["MiFRENNSettings", "INPUTS", "plane_from_angle", "rolling_residual", "sliding_residual", "slide_normal",
           "nominal_lever", "MAX_SETS", "MAX_RULES"]

INPUTS = ("angle", "force", "path")
"""The signals the network may read (docs/mifrenn.md §5, §8), all from the encoders and the wrist sensor."""

MAX_SETS = 100
"""Most linguistic sets on one input of the MiFRENN (the paper uses 3)."""
MAX_RULES = 1000
"""Most rules (the product of the inputs' sets): every rule's consequents are logged at every sample."""


@dataclass(frozen=True)
class MiFRENNSettings:
    r"""How the ``adaptive`` and ``mifrenn`` controllers learn the contact geometry (the same gains for both).

    The network: inputs the contact angle of the tip axis against the assumed normal
    :math:`\\hat\\theta` [rad] and the measured force magnitude :math:`\\|F\\|` [N]; outputs
    :math:`(\\hat\\psi, \\hat\\delta)` (docs/mifrenn.md gives each input's reason).
    """

    knowledge: float = 1.0  # [-] w: the lever prior r_hat - w p_hat (0: rigid tip, 1: nominal soft tip)
    young_modulus: float = 1.0e5  # [Pa] the nominal modulus behind the prior's p_hat (not the plant's)
    rate: float = 2.0e4  # [s²/m²] requested learning rate per control period (clipped to the bound)
    rate_safety: float = 0.5  # [-] fraction of the decrease bound an update may use
    clip: bool = True  # clip the rate to the bound (False only to show what the bound prevents)
    angle_sets: int = 3  # linguistic sets on theta_hat over [-angle_range, angle_range]
    angle_range: float = 0.6  # [rad]
    force_sets: int = 3  # linguistic sets on |F| over [0, 2 f_d]
    psi_max: float = 1.2  # [rad] box on the plane angle (and on delta, [-]): the planes the model admits
    min_speed: float = 1e-5  # [m/s] no learning while |s| is below it (nothing moves: no information)
    learn_force: float = 0.5  # [-] learn only while the measured normal force exceeds this fraction of f_d
    friction: float = 0.6  # [-] nominal friction coefficient: learn only while |T_hat| <= friction * N_hat
    # [-] exploring (sliding on purpose): skip a sample whose |eps| / |s| exceeds it (no turn explains it); the
    # rolling gate is tan(normal_prior_bound) instead (what a plane within the user's bound explains)
    consistency: float = 1.0
    posture_gain: float = 3.0  # [N·m/rad] holds the tip's orientation from touchdown (the free rolling posture)
    learn: bool = True
    # curved surfaces (docs/mifrenn.md §8): the network's inputs, by name, in order
    inputs: tuple[str, ...] = ("angle", "force")  # of "angle" (theta_hat), "force" (|F|), "path"
    path_sets: int = 9  # linguistic sets on the tip centre's travel along the estimated tangent ...
    path_range: float = 0.06  # [m] ... over [-range, range] from where it started
    slide_learning: bool = True  # while exploring (sliding): learn the normal from n_hat . v_O4 = 0
    slide_time: float = 0.15  # [s] ... removing T / slide_time of its residual a control period T (normalised)
    # the user's statement (docs/mifrenn.md §9, §10): the largest error of the assumed normal the user expects
    # (softtip run --normal-prior-bound). It sets the cone hold (the tangential set-point kept inside the friction
    # cone, nominal mu `friction`, of every plane within the bound of the learned one until learn_travel of
    # identifying motion is learned) and the rolling gate: a residual |eps| / |s| > tan(bound) is one no plane
    # within the bound explains. 0: no hold, and the rolling gate of a plane known exactly (tan 0 = 0: no rolling
    # learning). Default 1.2 rad: nothing known beyond the planes the model admits (Surface.planar, |tilt| <= 1.2).
    normal_prior_bound: float = 1.2  # [rad]
    learn_travel: float = 2e-4  # [m] the identifying motion (pressing, sliding) after which the plane counts as learned
    # learning from the slide (docs/mifrenn.md §10): the Yoshikawa-Sudou normal n ~ f - (f.v)v while the tip slides
    slide_identify: bool = True  # the learners take it as a measurement of the plane (force-velocity: always)
    slide_speed: float = 1e-3  # [m/s] the contact point's speed along the surface that counts as a slide ...
    slide_ratio: float = 2.0  # [-] ... and at least this many times the depth's rate (no press explains it)
    # the inputs the plane angle psi_hat reads (of `inputs`; docs/mifrenn.md §9): geometry, where the contact is, not
    # how hard it is pressed; the lever delta_hat reads every input (the penetration grows with the force)
    plane_inputs: tuple[str, ...] = ("angle", "path")

    def __post_init__(self) -> None:
        check_range("knowledge", self.knowledge, -3.0, 3.0)
        check_range("young_modulus", self.young_modulus, 1e2, 1e10, unit="Pa")
        check_range("rate", self.rate, 0.0, 1e12, unit="s²/m²")
        check_range("rate_safety", self.rate_safety, 0.0, 1.0, low_open=True)
        check_range("angle_range", self.angle_range, 0.05, 1.3, unit="rad")
        check_range("psi_max", self.psi_max, 0.0, 1.4, low_open=True, unit="rad")
        check_range("min_speed", self.min_speed, 0.0, 1.0, unit="m/s")
        check_range("posture_gain", self.posture_gain, 0.0, 1e3, unit="N·m/rad")
        check_range("learn_force", self.learn_force, 0.0, 10.0)
        check_range("friction", self.friction, 0.0, 100.0)
        check_range("consistency", self.consistency, 0.0, 100.0, low_open=True)
        if self.rate_safety >= 1.0:
            raise ParameterError("rate_safety", self.rate_safety, "a value in (0, 1)")
        inputs = tuple(self.inputs)
        if not inputs or len(set(inputs)) != len(inputs) or not set(inputs) <= set(INPUTS):
            raise ParameterError("mifrenn inputs", self.inputs, f"distinct names of {INPUTS}")
        object.__setattr__(self, "inputs", inputs)
        plane = tuple(self.plane_inputs)
        if len(set(plane)) != len(plane) or not set(plane) <= set(INPUTS):
            raise ParameterError("mifrenn plane_inputs", self.plane_inputs, f"distinct names of {INPUTS}")
        object.__setattr__(self, "plane_inputs", plane)
        check_range("path_range", self.path_range, 1e-4, 10.0, unit="m")
        check_range("slide_time", self.slide_time, 1e-4, 1e3, unit="s")
        check_range("normal_prior_bound", self.normal_prior_bound, 0.0, 1.5, unit="rad")
        check_range("slide_speed", self.slide_speed, 0.0, 10.0, low_open=True, unit="m/s")
        check_range("slide_ratio", self.slide_ratio, 0.0, 1e3)
        check_range("learn_travel", self.learn_travel, 0.0, 1.0, low_open=True, unit="m")
        for name in ("angle_sets", "force_sets", "path_sets"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, numbers.Integral) or not 2 <= n <= MAX_SETS:
                raise ParameterError(name, n, f"an integer in [2, {MAX_SETS}]")
        sets = {"angle": self.angle_sets, "force": self.force_sets, "path": self.path_sets}
        rules = math.prod(sets[i] for i in inputs)
        if rules > MAX_RULES:
            raise ParameterError("mifrenn sets", " × ".join(f"{sets[i]} {i}" for i in inputs),
                                 f"at most {MAX_RULES} rules (each rule's consequents are logged every sample)")

    def build(self, radius: float, f_d: float) -> MiFRENN:
        """The network, its consequents set from the knowledge at each rule's centre."""
        sets = {"angle": (np.linspace(-self.angle_range, self.angle_range, self.angle_sets), "theta"),
                "force": (np.linspace(0.0, 2.0 * f_d, self.force_sets), "force"),
                "path": (np.linspace(-self.path_range, self.path_range, self.path_sets), "path")}
        centers = [sets[k][0] for k in self.inputs]
        # psi_hat ignores the inputs not in plane_inputs (its consequents tied along them), delta_hat none
        ignores = [[i for i, k in enumerate(self.inputs) if k not in self.plane_inputs], []]
        net = MiFRENN(centers, n_outputs=2, beta_bounds=(-self.psi_max, self.psi_max), rate_safety=self.rate_safety,
                      labels=[[f"{sets[k][1]}{j}" for j in range(len(sets[k][0]))] for k in self.inputs],
                      ignores=ignores)
        w, E = self.knowledge, self.young_modulus
        ia = self.inputs.index("angle") if "angle" in self.inputs else None
        iF = self.inputs.index("force") if "force" in self.inputs else None

        def prior(c):  # the plane (psi = 0) and the nominal soft lever at the rule's force and angle
            f = c[iF] if iF is not None else f_d
            th = c[ia] if ia is not None else 0.0
            return [0.0, -w * nominal_lever(f, th, E) / radius]

        return net.init_from_function(prior)


def nominal_lever(f: float, theta: float, young_modulus: float) -> float:
    r"""The nominal soft tip's penetration :math:`\hat p = \sqrt{\max(f,0)\cos\theta/(\pi\hat E)}` [m]."""
    c = max(math.cos(theta), 0.0)
    return math.sqrt(max(f, 0.0) * c / (math.pi * young_modulus))


def plane_from_angle(n0: np.ndarray, t10: np.ndarray, psi: float) -> tuple[np.ndarray, np.ndarray]:
    r"""``(n_hat, t1_hat)``: the assumed plane turned by ψ about the bend axis (module docstring)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * n0 + s * t10, c * t10 - s * n0


def rolling_residual(n_hat: np.ndarray, t1_hat: np.ndarray, radius: float, delta: float,
                     v_o4: np.ndarray, omega_b: float) -> tuple[float, float, float]:
    r"""``(eps, s_psi, s_delta)``: the rolling residual [m/s] and its derivatives (module docstring).

    Args:
        n_hat: The estimated normal.
        t1_hat: The estimated tangent.
        radius: The nominal radius r̂ [m].
        delta: The lever correction δ̂ [-].
        v_o4: O4's velocity (world) [m/s].
        omega_b: The tip's angular velocity about the bend axis [rad/s].

    """
    d_hat = radius * (1.0 + delta)
    eps = t1_hat[0] * v_o4[0] + t1_hat[1] * v_o4[1] + t1_hat[2] * v_o4[2] - d_hat * omega_b
    s_psi = -(n_hat[0] * v_o4[0] + n_hat[1] * v_o4[1] + n_hat[2] * v_o4[2])
    return eps, s_psi, -radius * omega_b


def sliding_residual(n_hat: np.ndarray, t1_hat: np.ndarray, v_o4: np.ndarray) -> tuple[float, float]:
    r"""``(eps, s_psi)``: the sliding residual :math:`\hat n\cdot v_{O_4}` [m/s] and its derivative in ψ̂.

    While the tip slides along a surface at a regulated force its depth is steady, so its centre
    moves along the surface: :math:`n\cdot v_{O_4} = -\dot p \approx 0`. With the estimate turned by
    ψ̂, :math:`\partial\hat n/\partial\hat\psi = \hat t_1`, so :math:`s_\psi = \hat t_1\cdot v_{O_4}`
    (the lever is not seen: :math:`s_\delta = 0`). Encoders and the rigid model only.
    """
    eps = n_hat[0] * v_o4[0] + n_hat[1] * v_o4[1] + n_hat[2] * v_o4[2]
    s_psi = t1_hat[0] * v_o4[0] + t1_hat[1] * v_o4[1] + t1_hat[2] * v_o4[2]
    return eps, s_psi


def slide_normal(force: np.ndarray, v_slip: np.ndarray) -> tuple[np.ndarray, float]:
    r"""``(n, mu)``: the Yoshikawa–Sudou normal of a quasi-static Coulomb slide and the friction it implies.

    While the contact point slides at :math:`v` on a locally flat surface, the contact force is
    :math:`f = N n - \mu N \hat v` (the friction along :math:`-\hat v`, :math:`\hat v \perp n`), so

    .. math::

        f - (f\cdot\hat v)\,\hat v = N n,\qquad n = \frac{f - (f\cdot\hat v)\hat v}{\|f - (f\cdot\hat v)\hat v\|},
        \qquad \mu = -\frac{f\cdot\hat v}{\|f - (f\cdot\hat v)\hat v\|}

    (docs/mifrenn.md §10). ``force``: the contact force on the tip (world); ``v_slip``: the contact point's
    velocity along the surface (world, non-zero). Written out, no BLAS (the kernel's twin gives the same bits).
    """
    sp = math.sqrt(v_slip[0] * v_slip[0] + v_slip[1] * v_slip[1] + v_slip[2] * v_slip[2])
    vh = (v_slip[0] / sp, v_slip[1] / sp, v_slip[2] / sp)
    fv = force[0] * vh[0] + force[1] * vh[1] + force[2] * vh[2]
    w = np.array([force[0] - fv * vh[0], force[1] - fv * vh[1], force[2] - fv * vh[2]])
    nw = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    return w / nw, -fv / nw
