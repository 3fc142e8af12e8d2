r"""What a controller measures: joint encoders and a 6-axis wrist force/torque sensor.

The wrist sensor sits in the tip frame (the frame whose axis plays link 3's role) and measures
the **whole contact wrench** that the surface exerts on the tip, in its own axes, about the tip
frame's origin O4 (docs/controllers.md). With :math:`F` and :math:`\tau_F` the contact law's force and
torque at O4 and :math:`T = [t_1\ t_2]^\top\lambda` the rolling (or friction) multiplier acting
at the material point O5:

.. math::

    f_{\text{true}} = R^\top\,(F + T^\top\lambda), \qquad
    \tau_{\text{true}} = R^\top\,(\tau_F + (O_5 - O_4)\times T^\top\lambda)

with :math:`R` the tip frame's rotation. It is tared: the tip's own weight is not in the reading.

What a real sensor adds, in this order, at its own sample rate (sample and hold between samples):

1. **bias**: a constant offset of ``bias`` [N] on the force axes, along a seeded random
   direction, and ``bias × lever`` [N·m] on the torque axes;
2. **noise**: white Gaussian, standard deviation ``noise`` [N] on each force axis and
   ``noise × lever`` [N·m] on each torque axis (``lever`` = 1 cm: a typical F/T sensor's ratio);
3. **low-pass**: first order, cutoff ``cutoff`` [Hz], discretised exactly at the sample period
   :math:`T_s`: :math:`y_k = y_{k-1} + \alpha(x_k - y_{k-1})`, :math:`\alpha = 1 - e^{-2\pi f_c T_s}`.

The controller reads the latest sample taken strictly before its own instant: one step of delay,
the sensor-to-controller latency. It gets nothing else from the plant: no surface frame, no split
into normal and tangent forces. Splitting the reading is the controller's job, with its *assumed*
surface (:meth:`Sensors.force_world`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._linalg import mv, tmv
from .._validate import check_range
from ..exceptions import ParameterError

__all__ = ["WristSensor", "Sensors", "SensorState", "true_wrench", "pinned_array"]


def pinned_array(n: int) -> np.ndarray:
    """A read-only float64 vector of ``n`` zeros whose memory nobody can reallocate while it exists.

    What a controller is handed (the encoders' copies, the sensor's reading): numpy's ``resize`` refuses
    an array that does not own its data, and the ``bytearray`` under this one refuses to be resized
    while the array exports it. The compiled kernel writes into it through a raw pointer, so a
    controller that tried to resize or replace what it was given could otherwise make the kernel write
    into freed memory.
    """
    a = np.frombuffer(bytearray(8 * n), dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class WristSensor:
    """A 6-axis force/torque sensor in the tip frame (the defaults: an ideal sensor at 1 kHz)."""

    noise: float = 0.0  # [N] standard deviation of the force noise per axis
    bias: float = 0.0  # [N] magnitude of the constant force offset
    cutoff: float = 0.0  # [Hz] first-order low-pass cutoff (0: no filter)
    rate: float = 1000.0  # [Hz] sample rate
    lever: float = 0.01  # [m] torque noise and bias per newton of force noise and bias
    seed: int = 0  # seeds the noise and the bias direction

    def __post_init__(self) -> None:
        check_range("sensor noise", self.noise, 0.0, 100.0, unit="N")
        check_range("sensor bias", self.bias, 0.0, 100.0, unit="N")
        check_range("sensor cutoff", self.cutoff, 0.0, 1e6, unit="Hz")
        check_range("sensor rate", self.rate, 1.0, 1e6, unit="Hz")
        check_range("sensor lever", self.lever, 0.0, 1.0, unit="m")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParameterError("sensor seed", self.seed, "an integer >= 0")

    @property
    def ideal(self) -> bool:
        """True when the reading is the true wrench (no noise, bias or filter)."""
        return self.noise == 0.0 and self.bias == 0.0 and self.cutoff == 0.0


class Sensors:
    """What the controller is handed besides the encoders: the wrist sensor's latest reading.

    Attributes:
        wrench: (6,) read-only [N, N·m]: force then torque on the tip, in the tip frame, about O4.
        t: [s] the instant the reading was sampled (``-inf`` before the first sample).

    """

    __slots__ = ("_buf", "t")

    def __init__(self) -> None:
        self._buf = pinned_array(6)  # the simulator writes it in place (the kernel through a raw pointer)
        self.t = -math.inf

    @property
    def _w(self) -> np.ndarray:
        """The reading buffer (no setter: a controller cannot replace what the simulator writes into)."""
        return self._buf

    @property
    def wrench(self) -> np.ndarray:
        """The reading (6,), read-only: copy it to keep it."""
        return self._buf

    @property
    def force(self) -> np.ndarray:
        """The force part (3,) in the tip frame [N]."""
        return self._w[:3]

    def force_world(self, rotation_tip_to_world: np.ndarray) -> np.ndarray:
        """The measured force in world axes, given the tip frame's rotation from the encoders' kinematics."""
        return mv(rotation_tip_to_world, self._w[:3])

    def _set(self, w: np.ndarray, t: float) -> None:
        b = self._buf
        b.setflags(write=True)
        b[:] = w
        b.setflags(write=False)
        self.t = t

    def __repr__(self) -> str:
        return f"Sensors(t={self.t:.4g}, wrench={np.array2string(self._w, precision=4)})"


def true_wrench(rotation: np.ndarray, force: np.ndarray, torque: np.ndarray, tangent_basis: np.ndarray,
                lam: np.ndarray, o5_minus_o4: np.ndarray, out: np.ndarray) -> np.ndarray:
    """The contact wrench on the tip in the tip frame about O4 (module docstring), written into ``out``."""
    f_lam = tmv(tangent_basis, lam)
    f = force + f_lam
    r = o5_minus_o4
    tq = torque + np.array([r[1] * f_lam[2] - r[2] * f_lam[1], r[2] * f_lam[0] - r[0] * f_lam[2],
                            r[0] * f_lam[1] - r[1] * f_lam[0]])
    out[:3] = tmv(rotation, f)
    out[3:] = tmv(rotation, tq)
    return out


class SensorState:
    """The sensor's running state in one rollout: sample clock, filter memory, bias, random stream."""

    def __init__(self, sensor: WristSensor, dt: float) -> None:
        self.sensor = sensor
        self.period = 1.0 / sensor.rate
        if self.period < dt * (1 - 1e-9):
            raise ParameterError("sensor rate", sensor.rate, f"at most 1/dt = {1 / dt:g} Hz (it samples the plant)")
        scale = np.array([1.0, 1.0, 1.0, sensor.lever, sensor.lever, sensor.lever])
        if sensor.bias > 0.0 or sensor.noise > 0.0:  # the stream: the bias direction first, then the noise
            self.rng: np.random.Generator | None = np.random.default_rng(sensor.seed)
            direction = self.rng.normal(size=6)
            direction[:3] /= np.linalg.norm(direction[:3])
            direction[3:] /= np.linalg.norm(direction[3:])
            self.bias = sensor.bias * scale * direction
        else:  # an ideal sensor draws nothing (a generator costs ~50 us to seed)
            self.rng = None
            self.bias = np.zeros(6)
        self.noise_std = sensor.noise * scale
        self.alpha = 1.0 - math.exp(-2 * math.pi * sensor.cutoff * self.period) if sensor.cutoff > 0 else 1.0
        self.y = np.zeros(6)  # the filter starts from rest
        self.next_sample = 0.0

    def due(self, t: float) -> bool:
        """True when the sensor takes a sample at ``t`` (its own clock, on the simulation grid)."""
        return t >= self.next_sample - 1e-9 * self.period

    def sample(self, t: float, true: np.ndarray) -> np.ndarray:
        """Take a sample of the true wrench at ``t``; returns the filtered reading."""
        s = self.sensor
        x = true + self.bias
        if s.noise > 0.0:
            x = x + self.noise_std * self.rng.standard_normal(6)
        self.y += self.alpha * (x - self.y)  # alpha = 1 without a filter: y = x
        self.next_sample += self.period
        return self.y
