r"""The robot model: a fixed-base URDF in Pinocchio, with the tip frame that carries the soft tip.

:func:`load_arm` validates the file (:mod:`softtip_pin.robot.urdf_check`), builds the
Pinocchio model with urdfdom's C++ messages kept off the terminal, and returns an
:class:`Arm`. Every dynamic term comes from Pinocchio; nothing here is
hand-written dynamics:

* :math:`M(q)` — CRBA, symmetrised;
* :math:`C(q,\dot q)` — Pinocchio's Coriolis matrix, for which
  :math:`\dot M - 2C` is skew-symmetric;
* :math:`g(q)`, :math:`h(q,\dot q) = C\dot q + g` (RNEA);
* the tip frame's world-aligned Jacobian (6×nv, linear rows first) and its drift
  :math:`\dot J \dot q` (classical acceleration at zero joint acceleration);
* forward dynamics (ABA).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from .._validate import as_vector
from ..exceptions import FrameNotFoundError, URDFError
from .resources import example_robot_data_share, shipped_urdf_path
from .urdf_check import URDFSummary, read_urdf_text, validate_urdf

__all__ = ["Arm", "load_arm", "data_memory_estimate", "MAX_DATA_BYTES"]

MAX_DATA_BYTES = 2 * 1024**3
"""Largest ``pinocchio.Data`` we build [bytes] (also at most half of the memory available)."""


def data_memory_estimate(nv: int) -> int:
    """Peak memory [bytes] of ``model.createData()`` for a chain of ``nv`` degrees of freedom.

    Measured with Pinocchio 4.1 (peak resident set of a serial chain): 2 MB at 25 joints,
    39 MB at 100, 0.5 GB at 200, 1.7 GB at 300; it grows as nv³. 70·nv³ bytes bounds every
    measurement from above (measured: 4 GB at 400, 24 GB at 998).
    """
    return int(70 * nv**3 + 8 * 1024**2)


def _available_memory() -> int:
    """MemAvailable from /proc/meminfo [bytes], or a large number where there is none."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 1 << 62


DATA_PER_RUN = 4
"""Pinocchio ``Data`` a command holds at once for one robot: the Arm's, the Plant's, the kernel's copy (C++)
and the viewer's (a controller that builds its own Plant adds none: it shares the simulation's)."""


def check_data_memory(where: str, nv: int) -> None:
    """Refuse a model whose ``Data`` would not fit, before building it (in microseconds, not an OOM kill).

    The estimate counts the :data:`DATA_PER_RUN` copies a ``softtip run`` builds, not one: a 280-joint
    chain passes the one-Data bound (1.5 GB) and needs more than 4 GB in a run.
    """
    need = DATA_PER_RUN * data_memory_estimate(nv)
    budget = min(MAX_DATA_BYTES, _available_memory() // 2)
    if need > budget:
        raise URDFError(
            where, f"has {nv} degrees of freedom: Pinocchio's data for it ({DATA_PER_RUN} copies: the model's, the "
            f"plant's, the kernel's and the viewer's) needs about {need / 1e9:.1f} GB, over the "
            f"{budget / 1e9:.1f} GB this machine can give (min of {MAX_DATA_BYTES / 1e9:.1f} GB and half the free "
            "memory); use a robot with fewer joints."
        )


@contextlib.contextmanager
def _quiet_stderr():
    """Send file descriptor 2 to a temporary file; yield a callable that returns what was written.

    urdfdom prints parse errors from C++ straight to fd 2, past Python's sys.stderr.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as buf:
        os.dup2(buf.fileno(), 2)
        captured: list[str] = []
        try:
            yield captured
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            buf.seek(0)
            captured.append(buf.read().decode("utf-8", "replace"))


class Arm:
    """A fixed-base robot model with a tip frame; the dynamics are Pinocchio's.

    Build it with :func:`load_arm`. Methods take ``q`` (nq,) and ``v`` (nv,) and
    return new arrays; the simulator's hot loop uses :attr:`model` and its own
    ``pinocchio.Data`` instead.
    """

    def __init__(self, model, urdf_path: str, tip_frame: str, summary: URDFSummary,
                 package_dirs: tuple[str, ...] = ()) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = model
        check_data_memory(str(urdf_path), int(model.nv))
        self.data = model.createData()
        self.urdf_path = str(urdf_path)
        self.summary = summary
        self.package_dirs = tuple(package_dirs)
        names = [f.name for f in model.frames]
        if tip_frame not in names or not model.existFrame(tip_frame):
            raise FrameNotFoundError(self.urdf_path, tip_frame, names)
        self.tip_frame = tip_frame
        self.tip_frame_id = model.getFrameId(tip_frame)

    @property
    def tip_sphere_radius(self) -> float | None:
        """[m] The radius of the sphere the URDF draws at the tip frame, if the tip frame is a link with one.

        ``softtip urdf --tip-radius`` writes it; :func:`softtip_pin.sim.prepare.fit_tip_radius` makes it the
        simulated tip's radius (nominal, and true unless the scenario asks for a mismatch).
        """
        info = next((k for k in self.summary.links if k.name == self.tip_frame), None)
        return None if info is None else info.sphere_radius

    # --- sizes and names -------------------------------------------------
    @property
    def nq(self) -> int:
        """Size of a configuration vector."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of degrees of freedom (size of v, tau)."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, in the order of q and v."""
        return tuple(self.model.names[i] for i in range(1, self.model.njoints))

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Every frame of the model."""
        return tuple(f.name for f in self.model.frames)

    @property
    def total_mass(self) -> float:
        """Total mass of the robot [kg]."""
        return float(sum(inert.mass for inert in self.model.inertias))

    @property
    def lower_limits(self) -> np.ndarray:
        """Lower position limits (nq,)."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def upper_limits(self) -> np.ndarray:
        """Upper position limits (nq,)."""
        return np.array(self.model.upperPositionLimit)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (all joint angles zero)."""
        return np.array(self._pin.neutral(self.model))

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly inside the joint limits (clipped to ±π)."""
        lo = np.maximum(self.lower_limits, -np.pi)
        hi = np.minimum(self.upper_limits, np.pi)
        if self.nq != self.nv:  # continuous joints (cos, sin): go through integrate
            return np.array(self._pin.integrate(self.model, self.neutral(), rng.uniform(-np.pi, np.pi, self.nv)))
        return rng.uniform(lo, hi)

    # --- input checks ----------------------------------------------------
    def _q(self, q) -> np.ndarray:
        return as_vector("q", q, self.nq)

    def _v(self, v, name: str = "v") -> np.ndarray:
        return as_vector(name, v, self.nv)

    # --- dynamics ----------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        r"""Joint-space inertia :math:`M(q)` (nv×nv), symmetric positive definite [kg·m²]."""
        M = np.array(self._pin.crba(self.model, self.data, self._q(q)))
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q, v) -> np.ndarray:
        r"""Pinocchio's Coriolis matrix :math:`C(q,\dot q)`; :math:`\dot M - 2C` is skew."""
        return np.array(self._pin.computeCoriolisMatrix(self.model, self.data, self._q(q), self._v(v)))

    def gravity(self, q) -> np.ndarray:
        r"""Generalized gravity :math:`g(q)` [N·m]: the torque that holds the arm still."""
        return np.array(self._pin.computeGeneralizedGravity(self.model, self.data, self._q(q)))

    def nonlinear_effects(self, q, v) -> np.ndarray:
        r""":math:`C(q,\dot q)\dot q + g(q)` [N·m]."""
        return np.array(self._pin.nonLinearEffects(self.model, self.data, self._q(q), self._v(v)))

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        r"""Free-motion acceleration :math:`\ddot q = M^{-1}(\tau - C\dot q - g)` (ABA)."""
        return np.array(self._pin.aba(self.model, self.data, self._q(q), self._v(v), self._v(tau, "tau")))

    def kinetic_energy(self, q, v) -> float:
        r""":math:`\tfrac12 \dot q^\top M \dot q` [J]."""
        return float(self._pin.computeKineticEnergy(self.model, self.data, self._q(q), self._v(v)))

    def potential_energy(self, q) -> float:
        """Gravitational potential energy [J] (zero at the base height)."""
        return float(self._pin.computePotentialEnergy(self.model, self.data, self._q(q)))

    # --- tip kinematics ------------------------------------------------------
    def _placement(self, q):
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tip_frame_id)

    def tip_position(self, q) -> np.ndarray:
        """Tip frame origin O4 in the world frame [m], shape (3,)."""
        return np.array(self._placement(self._q(q)).translation)

    def tip_rotation(self, q) -> np.ndarray:
        """Rotation of the tip frame in the world frame (3×3)."""
        return np.array(self._placement(self._q(q)).rotation)

    def tip_jacobian(self, q) -> np.ndarray:
        """World-aligned Jacobian of the tip frame (6×nv): linear rows [m/rad] first, then angular."""
        pin = self._pin
        return np.array(pin.computeFrameJacobian(
            self.model, self.data, self._q(q), self.tip_frame_id, pin.LOCAL_WORLD_ALIGNED))

    def tip_jacobian_dot_times_v(self, q, v) -> np.ndarray:
        r"""Drift :math:`\dot J(q,\dot q)\,\dot q` of the tip (6,), world-aligned.

        The classical linear acceleration [m/s²] and the angular acceleration [rad/s²] at zero joint
        acceleration.
        """
        pin = self._pin
        q, v = self._q(q), self._v(v)
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.nv))
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.concatenate([np.array(acc.linear), np.array(acc.angular)])

    def __repr__(self) -> str:
        return f"Arm({Path(self.urdf_path).name!r}, nq={self.nq}, nv={self.nv}, tip_frame={self.tip_frame!r})"


def load_arm(urdf: str | Path | None = None, *, tip_frame: str = "tip",
             package_dirs: tuple[str | Path, ...] = ()) -> Arm:
    """Load a fixed-base URDF into Pinocchio and return an :class:`Arm`.

    Args:
        urdf: Path of the URDF; ``None`` loads the shipped 3-DoF soft-tip arm.
        tip_frame: The frame at the centre O4 of the soft hemispherical tip. Its x axis
            plays link 3's role (the tip axis); see :mod:`softtip_pin.physics.contact`.
        package_dirs: Extra folders for ``package://`` URIs; example-robot-data's share
            folder is always added when that package is installed.

    Raises:
        URDFError: The file is missing, hostile, malformed or physically invalid, or
            Pinocchio refuses it. The message names the file and the fault.
        FrameNotFoundError: ``tip_frame`` is not in the model (the message lists the frames).

    """
    import pinocchio as pin

    path = Path(shipped_urdf_path() if urdf is None else urdf)
    text = read_urdf_text(path)
    summary = validate_urdf(text, str(path))
    if tip_frame not in summary.frame_names:
        raise FrameNotFoundError(str(path), tip_frame, summary.frame_names)
    if tip_frame in {k.name for k in summary.links} and tip_frame in {j.name for j in summary.joints}:
        # Pinocchio makes a frame of each (some robots do this, Unitree's z1): the tip would be either
        raise URDFError(str(path), f"'{tip_frame}' names both a link and a joint, so the tip frame is ambiguous; "
                        "rename one of them in the URDF, or choose another --tip-frame.")
    check_data_memory(str(path), len(summary.actuated_joints))
    on_chain = [j for j in summary.chain_to(tip_frame) if j.mimic is not None]
    if on_chain:
        j = on_chain[0]
        raise URDFError(
            str(path), f"joint '{j.name}' between the root and the tip frame '{tip_frame}' is a <mimic> joint "
            f"(it copies '{j.mimic}'), which is not supported: Pinocchio would make it an independent joint, so "
            "the tip would not move as the robot's does; remove the <mimic> element or make the joint fixed."
        )
    with _quiet_stderr() as captured:
        try:
            model = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as e:
            err = e
        else:
            err = None
    if err is not None:
        detail = " ".join(captured[0].split()) if captured and captured[0].strip() else str(err)
        raise URDFError(str(path), f"Pinocchio could not build a model ({detail[:300]}).") from err
    _compare_inertias(str(path), summary, model)
    dirs = [str(Path(d)) for d in package_dirs]
    try:
        dirs.append(str(example_robot_data_share()))
    except Exception:  # noqa: BLE001 - example-robot-data is only needed for its meshes
        pass
    return Arm(model, str(path.resolve()), tip_frame, summary, tuple(dirs))


def _compare_inertias(where: str, summary: URDFSummary, model) -> None:
    """Refuse a model whose loaded masses or inertias differ from those the validator read.

    The validator parses numbers with urdfdom's grammar; this is the second line: should the
    two ever read a number differently, the robot is refused instead of simulated with the
    wrong mass. Each moving joint carries the links fixed to its child; Pinocchio merges them.
    For a joint that carries one link, the centre of mass and the inertia are compared too.
    """
    links = {lk.name: lk for lk in summary.links}
    fixed_children: dict[str, list[str]] = {}
    for j in summary.joints:
        if j.type == "fixed":
            fixed_children.setdefault(j.parent, []).append(j.child)

    def cluster(link: str) -> list[str]:
        out, stack = [], [link]
        while stack:
            ln = stack.pop()
            out.append(ln)
            stack.extend(fixed_children.get(ln, ()))
        return out

    for j in summary.actuated_joints:
        if not model.existJointName(j.name):
            raise URDFError(where, f"Pinocchio's model has no joint '{j.name}', which the file defines.")
        inert = model.inertias[model.getJointId(j.name)]
        members = cluster(j.child)
        mass = sum(links[ln].mass for ln in members)
        loaded = float(inert.mass)
        ok = np.isfinite(loaded) and abs(loaded - mass) <= 1e-9 * max(1.0, abs(mass))
        if ok and len(members) == 1 and mass > 0.0:
            lk = links[j.child]
            ok = (np.allclose(np.array(inert.lever), lk.com, rtol=1e-9, atol=1e-12)
                  and np.allclose(np.array(inert.inertia), np.reshape(lk.inertia, (3, 3)), rtol=1e-7, atol=1e-12))
        if not ok:
            raise URDFError(
                where, f"Pinocchio loaded joint '{j.name}' with mass {loaded:g} kg where the file reads "
                f"{mass:g} kg (or a different inertia): a number it reads differently; write every number "
                "in plain decimal notation."
            )
