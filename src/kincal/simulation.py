"""Virtual robots: manufacturing errors, joint compliance under gravity, encoder and measurement noise.

A :class:`VirtualRobot` stands in for a real arm in the paper's simulation study (sec. 4.1.2)
and in the simulated experiment (sec. 5):

* its *geometric* truth is the nominal model with every identified parameter perturbed
  uniformly within the manufacturing tolerances of sec. 2.4 (up to 5 mm and 5 deg per link);
* its *non-geometric* errors are joint compliance under gravity, the "stiffness deficit" the
  paper names as the main cause of the residual error of the real ARIA (sec. 5.3). Joint
  ``i`` deflects by ``tau_i / k_i``, its gravity torque over its stiffness; the torque is
  computed from the link frames with link centres of mass and gravity along ``-z`` of the
  base frame. The encoders read the motor side, so the link angles solve the small fixed
  point ``q_link = q + tau(q_link) / k`` and the true pose is ``FK(true, q_link)``;
* the joint encoders have white noise, and the pose measurement system (a CMM, the
  calibration fixture, a motion-capture system) has white position and rotation noise and,
  for a motion-capture system, a base-registration error: one small rigid transform per
  session between the frame it reports in and the true base frame.

Everything is SI: lengths [m], angles [rad], masses [kg], stiffness [N m / rad] (N / m for a
prismatic joint). :meth:`SimulationConfig.geometric` gives the pure geometric case, with no
compliance and no noise. The mass and stiffness values of :meth:`Compliance.aria` and their
reasoning are in ``docs/study.md``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.dataset import Dataset
from kincal.kinematics import forward_kinematics, inverse_kinematics, link_frames
from kincal.model import Robot
from kincal.spatial import (
    exp_so3,
    invert_transform,
    pose_error,
    transform_from_rotation_translation,
)
from kincal.units import MANUFACTURING_ANGLE, MANUFACTURING_LENGTH

__all__ = [
    "Compliance",
    "ManufacturingErrors",
    "MeasurementSystem",
    "SimulationConfig",
    "VirtualRobot",
    "gravity_torques",
    "perturb_parameters",
    "perturb_poses",
    "virtual_robot",
]

Array = NDArray[np.float64]
RNGLike = np.random.Generator | int | None

#: standard gravity [m/s^2]
G0 = 9.80665


def _nonneg(value: float, name: str, unit: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"{name}: expected a finite number >= 0 [{unit}], got {value!r}")
    return v


# ----------------------------------------------------------------------------------------
# geometric errors


@dataclass(frozen=True)
class ManufacturingErrors:
    """Uniform manufacturing errors of the identified parameters (paper sec. 2.4).

    Attributes
    ----------
    length : float
        Half-width of the uniform error of every identified length parameter [m]
        (default 5 mm, sec. 2.4 "translational inaccuracies ... of up to 5 mm").
    angle : float
        Half-width for every identified angle parameter [rad] (default 5 deg).
    """

    length: float = MANUFACTURING_LENGTH
    angle: float = MANUFACTURING_ANGLE

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", _nonneg(self.length, "length", "m"))
        object.__setattr__(self, "angle", _nonneg(self.angle, "angle", "rad"))


def perturb_parameters(
    robot: Robot, errors: ManufacturingErrors | None = None, rng: RNGLike = None
) -> Robot:
    """A copy of ``robot`` with every identified geometric parameter perturbed uniformly.

    Parameters
    ----------
    robot : Robot
        Nominal model; its identify mask says which parameters are perturbed.
    errors : ManufacturingErrors, optional
        Tolerances (default: sec. 2.4, 5 mm and 5 deg).
    rng : numpy Generator, int or None
    """
    errors = ManufacturingErrors() if errors is None else errors
    gen = np.random.default_rng(rng)
    # the compliances c_i are not manufacturing errors: they stay at their nominal values
    mask = robot.identify_mask & ~robot.is_compliance
    span = np.where(robot.is_length, errors.length, errors.angle)
    p = robot.parameters.copy()
    p[mask] += gen.uniform(-1.0, 1.0, size=int(mask.sum())) * span[mask]
    return robot.with_parameters(p)


# ----------------------------------------------------------------------------------------
# joint compliance


@dataclass(frozen=True)
class Compliance:
    """Joint compliance under gravity: masses, centres of mass and joint stiffnesses.

    Link ``i`` (moved by joint ``i``, frame ``i``) is a point mass ``masses[i]`` on the
    segment from the origin of frame ``i`` to the origin of frame ``i - 1`` (a point fixed in
    link ``i``, it lies on joint ``i``'s axis) at ``com_fraction[i]`` of the way
    (0: at frame ``i``, 1: at frame ``i - 1``), plus ``com_offset[i]`` in frame ``i``. The
    payload (the probe or fixture contact element) is a point mass at ``payload_com`` in the
    tool frame.

    Attributes
    ----------
    masses : tuple of float, length n
        Link masses [kg].
    com_fraction : tuple of float, length n
        Position of each centre of mass along its link segment [-].
    stiffness : tuple of float, length n
        Joint stiffness [N m/rad] (revolute) or [N/m] (prismatic); ``inf`` for a rigid joint.
    com_offset : tuple of 3-tuples, optional
        Extra offset of each centre of mass in its link frame [m] (default zero).
    payload_mass : float
        [kg].
    payload_com : tuple of 3 float
        Payload centre of mass in the tool frame [m].
    gravity : float
        Magnitude of gravity, along ``-z`` of the base frame [m/s^2].
    """

    masses: tuple[float, ...]
    com_fraction: tuple[float, ...]
    stiffness: tuple[float, ...]
    com_offset: tuple[tuple[float, float, float], ...] | None = None
    payload_mass: float = 0.0
    payload_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: float = G0

    def __post_init__(self) -> None:
        n = len(self.masses)
        for name in ("com_fraction", "stiffness"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"{name}: expected {n} entries (one per link, as masses), "
                    f"got {len(getattr(self, name))}"
                )
        masses = tuple(_nonneg(m, f"masses[{i}]", "kg") for i, m in enumerate(self.masses))
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "com_fraction", tuple(float(f) for f in self.com_fraction))
        stiff = tuple(float(k) for k in self.stiffness)
        for i, k in enumerate(stiff):
            if not k > 0:
                raise ValueError(f"stiffness[{i}]: expected > 0 [N m/rad], got {k!r}")
        object.__setattr__(self, "stiffness", stiff)
        if self.com_offset is not None:
            off = np.asarray(self.com_offset, dtype=np.float64)
            if off.shape != (n, 3) or not np.all(np.isfinite(off)):
                raise ValueError(f"com_offset: expected finite shape ({n}, 3), got {off.shape}")
            object.__setattr__(self, "com_offset", tuple(tuple(map(float, r)) for r in off))
        object.__setattr__(self, "payload_mass", _nonneg(self.payload_mass, "payload_mass", "kg"))
        pc = tuple(float(x) for x in self.payload_com)
        if len(pc) != 3:
            raise ValueError(f"payload_com: expected 3 numbers [m], got {len(pc)}")
        object.__setattr__(self, "payload_com", pc)
        object.__setattr__(self, "gravity", _nonneg(self.gravity, "gravity", "m/s^2"))

    @property
    def n_links(self) -> int:
        """Number of links ``n``."""
        return len(self.masses)

    @property
    def total_mass(self) -> float:
        """Moving mass, links and payload [kg]."""
        return float(sum(self.masses) + self.payload_mass)

    @classmethod
    def aria(cls) -> Compliance:
        """A plausible ARIA: a 6 kg-class carbon-fibre arm with harmonic-drive joints.

        Masses [kg] 1.0, 1.5, 0.8, 1.0, 0.5, 0.3 plus a 0.3 kg probe (5.4 kg moving; with the
        aluminium base about 6 kg); stiffness [N m/rad] 1.5e4, 1.2e4, 1.0e4, 4e3, 4e3, 2e3
        (the large joints ~1e4, the wrist less). These are engineering estimates, not the
        maker's data; ``docs/study.md`` gives the reasoning.
        """
        return cls(
            masses=(1.0, 1.5, 0.8, 1.0, 0.5, 0.3),
            com_fraction=(0.5, 0.4, 0.5, 0.3, 0.5, 0.5),
            stiffness=(1.5e4, 1.2e4, 1.0e4, 4.0e3, 4.0e3, 2.0e3),
            payload_mass=0.3,
            payload_com=(0.0, 0.0, 0.0),
        )

    def scaled(self, stiffness_factor: float) -> Compliance:
        """A copy with every stiffness multiplied by ``stiffness_factor`` (> 0)."""
        if not stiffness_factor > 0:
            raise ValueError(f"stiffness_factor: expected > 0, got {stiffness_factor!r}")
        return dataclasses.replace(
            self, stiffness=tuple(k * stiffness_factor for k in self.stiffness)
        )


def _body_points(robot: Robot, compliance: Compliance, frames: Array) -> Array:
    """Centres of mass (N, n + 1, 3) in the base frame: links 1..n then the payload."""
    o = frames[:, :, :3, 3]  # (N, n + 1, 3)
    f = np.asarray(compliance.com_fraction)[None, :, None]
    c = o[:, 1:] + f * (o[:, :-1] - o[:, 1:])
    if compliance.com_offset is not None:
        off = np.asarray(compliance.com_offset)
        c = c + np.einsum("nkij,kj->nki", frames[:, 1:, :3, :3], off)
    T_tool = frames[:, -1] @ robot.T_n_tool
    pc = T_tool[:, :3, :3] @ np.asarray(compliance.payload_com) + T_tool[:, :3, 3]
    return np.concatenate([c, pc[:, None, :]], axis=1)


def gravity_torques(robot: Robot, compliance: Compliance, q_link: ArrayLike) -> Array:
    """Gravity torque on every joint [N m] (force [N] for a prismatic joint), shape (N, n).

    ``tau_i = z_{i-1} . sum_{j >= i} (c_j - o_{i-1}) x (m_j g)`` with ``g = (0, 0, -gravity)``
    in the base frame; the sum runs over the links moved by joint ``i`` and the payload.
    The torque is the one gravity applies to the joint, so a positive ``tau_i`` turns joint
    ``i`` in its positive direction.
    """
    q = robot.check_joints(q_link, "q_link")
    if compliance.n_links != robot.n_joints:
        raise ValueError(
            f"compliance: has {compliance.n_links} links, the robot {robot.n_joints} joints"
        )
    F = link_frames(robot, q)
    bodies = _body_points(robot, compliance, F)  # (N, n + 1, 3)
    m = np.array([*compliance.masses, compliance.payload_mass])
    # suffix sums over the bodies moved by joint i: links i..n and the payload
    Mc = np.cumsum((m[None, :, None] * bodies)[:, ::-1], axis=1)[:, ::-1][:, :-1]  # (N, n, 3)
    M = np.cumsum(m[::-1])[::-1][:-1]  # (n,)
    g = np.array([0.0, 0.0, -compliance.gravity])
    z = F[:, :-1, :3, 2]  # axis of joint i: z of frame i-1
    o = F[:, :-1, :3, 3]
    moment = np.cross(Mc - M[None, :, None] * o, g)
    tau_rev = np.einsum("nki,nki->nk", z, moment)
    force_pri = z @ g * M[None, :]
    out: Array = np.where(robot.revolute[None, :], tau_rev, force_pri)
    return out


# ----------------------------------------------------------------------------------------
# pose measurement


@dataclass(frozen=True)
class MeasurementSystem:
    """A pose measurement system: white noise and a per-session base-registration error.

    Attributes
    ----------
    name : str
    position_std : float
        Standard deviation of the position noise, per axis [m].
    rotation_std : float
        Standard deviation of the rotation noise, per axis of the rotation vector [rad].
    registration_position_std : float
        Standard deviation, per axis, of the translation of the registration error [m].
    registration_rotation_std : float
        The same for its rotation [rad].
    """

    name: str = "cmm"
    position_std: float = 0.0
    rotation_std: float = 0.0
    registration_position_std: float = 0.0
    registration_rotation_std: float = 0.0

    def __post_init__(self) -> None:
        for f in ("position_std", "registration_position_std"):
            object.__setattr__(self, f, _nonneg(getattr(self, f), f, "m"))
        for f in ("rotation_std", "registration_rotation_std"):
            object.__setattr__(self, f, _nonneg(getattr(self, f), f, "rad"))

    @classmethod
    def exact(cls) -> MeasurementSystem:
        """No noise, no registration error (the pure geometric study)."""
        return cls(name="exact")

    @classmethod
    def cmm(cls) -> MeasurementSystem:
        """A coordinate measuring machine / laser tracker: 0.02 mm, 0.005 deg."""
        return cls(name="cmm", position_std=2e-5, rotation_std=float(np.deg2rad(0.005)))

    @classmethod
    def fixture(cls) -> MeasurementSystem:
        """The calibration fixture: slot machining and seating, 0.05 mm, 0.02 deg."""
        return cls(name="fixture", position_std=5e-5, rotation_std=float(np.deg2rad(0.02)))

    @classmethod
    def motion_capture(cls) -> MeasurementSystem:
        """OptiTrack-class motion capture (sec. 5.1): 0.2 mm, 0.1 deg, registration 0.3 mm, 0.05 deg."""
        return cls(
            name="motion-capture",
            position_std=2e-4,
            rotation_std=float(np.deg2rad(0.1)),
            registration_position_std=3e-4,
            registration_rotation_std=float(np.deg2rad(0.05)),
        )

    @property
    def is_exact(self) -> bool:
        """True when it adds neither noise nor registration error."""
        return (
            self.position_std == 0.0
            and self.rotation_std == 0.0
            and self.registration_position_std == 0.0
            and self.registration_rotation_std == 0.0
        )

    def draw_registration(self, rng: RNGLike = None) -> Array:
        """One session's registration error ``T_reported_base`` (4, 4)."""
        gen = np.random.default_rng(rng)
        p = gen.normal(0.0, 1.0, 3) * self.registration_position_std
        phi = gen.normal(0.0, 1.0, 3) * self.registration_rotation_std
        return transform_from_rotation_translation(exp_so3(phi), p)

    def corrupt(self, T: ArrayLike, rng: RNGLike = None) -> Array:
        """Poses (N, 4, 4) with white noise: ``p + e_p``, ``exp(S(e_phi)) R``."""
        gen = np.random.default_rng(rng)
        return perturb_poses(T, self.position_std, self.rotation_std, gen)


def perturb_poses(
    T: ArrayLike, position_std: float, rotation_std: float, rng: RNGLike = None
) -> Array:
    """Poses (N, 4, 4) with Gaussian position [m] and spatial rotation-vector [rad] noise."""
    Ta = np.array(T, dtype=np.float64)
    if Ta.ndim == 2:
        Ta = Ta[None]
    if Ta.ndim != 3 or Ta.shape[1:] != (4, 4):
        raise ValueError(f"T: expected shape (N, 4, 4), got {Ta.shape}")
    gen = np.random.default_rng(rng)
    N = Ta.shape[0]
    dp = gen.normal(0.0, 1.0, (N, 3)) * position_std
    dphi = gen.normal(0.0, 1.0, (N, 3)) * rotation_std
    out = Ta.copy()
    out[:, :3, 3] += dp
    out[:, :3, :3] = exp_so3(dphi) @ Ta[:, :3, :3]
    return out


# ----------------------------------------------------------------------------------------
# configuration and the virtual robot


@dataclass(frozen=True)
class SimulationConfig:
    """Everything a virtual robot needs besides its nominal model.

    Attributes
    ----------
    manufacturing : ManufacturingErrors
        Geometric errors (sec. 2.4).
    compliance : Compliance or None
        Joint compliance under gravity; None for a rigid arm.
    joint_noise_std : float
        Encoder noise, per joint [rad] (default 1e-5 rad, 0.0006 deg).
    measurement : MeasurementSystem
        How tool poses are measured in acquisition.
    """

    manufacturing: ManufacturingErrors = field(default_factory=ManufacturingErrors)
    compliance: Compliance | None = field(default_factory=Compliance.aria)
    joint_noise_std: float = 1e-5
    measurement: MeasurementSystem = field(default_factory=MeasurementSystem.fixture)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "joint_noise_std", _nonneg(self.joint_noise_std, "joint_noise_std", "rad")
        )

    @classmethod
    def geometric(cls, manufacturing: ManufacturingErrors | None = None) -> SimulationConfig:
        """The pure geometric case: manufacturing errors only; rigid, noise-free."""
        return cls(
            manufacturing=ManufacturingErrors() if manufacturing is None else manufacturing,
            compliance=None,
            joint_noise_std=0.0,
            measurement=MeasurementSystem.exact(),
        )

    @property
    def nongeometric(self) -> bool:
        """True when anything besides the geometric errors is on."""
        return (
            self.compliance is not None
            or self.joint_noise_std > 0.0
            or not self.measurement.is_exact
        )

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (SI units), for reports."""
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class VirtualRobot:
    """A simulated arm: geometric truth, compliance, encoder noise and a measurement system.

    Attributes
    ----------
    nominal : Robot
        The model the controller believes (paper Table 1 for ARIA).
    true : Robot
        The geometric truth (same identify mask).
    compliance : Compliance or None
    joint_noise_std : float
        Encoder noise [rad].
    measurement : MeasurementSystem
        Default system of :meth:`measure` and :meth:`place`.
    """

    nominal: Robot
    true: Robot
    compliance: Compliance | None = None
    joint_noise_std: float = 0.0
    measurement: MeasurementSystem = field(default_factory=MeasurementSystem.exact)

    def __post_init__(self) -> None:
        if self.true.n_joints != self.nominal.n_joints:
            raise ValueError(
                f"true: expected {self.nominal.n_joints} joints like nominal, "
                f"got {self.true.n_joints}"
            )
        if self.compliance is not None and self.compliance.n_links != self.true.n_joints:
            raise ValueError(
                f"compliance: has {self.compliance.n_links} links, the robot "
                f"{self.true.n_joints} joints"
            )
        object.__setattr__(
            self, "joint_noise_std", _nonneg(self.joint_noise_std, "joint_noise_std", "rad")
        )

    @property
    def rigid(self) -> bool:
        """True without compliance."""
        return self.compliance is None

    def with_measurement(self, system: MeasurementSystem) -> VirtualRobot:
        """A copy measured by another system."""
        return dataclasses.replace(self, measurement=system)

    def rigid_copy(self) -> VirtualRobot:
        """The same geometry without compliance and noise (the pure geometric twin)."""
        return dataclasses.replace(
            self, compliance=None, joint_noise_std=0.0, measurement=MeasurementSystem.exact()
        )

    # -- compliance -----------------------------------------------------------------------
    def gravity_torques(self, q_link: ArrayLike) -> Array:
        """Gravity torques (N, n) at link angles ``q_link`` [N m]; zeros when rigid."""
        q = self.true.check_joints(q_link, "q_link")
        if self.compliance is None:
            return np.zeros_like(q)
        return gravity_torques(self.true, self.compliance, q)

    def _deflection_at_link(self, q_link: Array) -> Array:
        if self.compliance is None:
            return np.zeros_like(q_link)
        k = np.asarray(self.compliance.stiffness)
        out: Array = gravity_torques(self.true, self.compliance, q_link) / k[None, :]
        return out

    def link_angles(self, q: ArrayLike, *, tol: float = 1e-15, max_iter: int = 50) -> Array:
        """Link-side joint angles (N, n): the fixed point ``q_link = q + tau(q_link) / k``.

        ``q`` are motor-side (encoder) angles [rad]. The map is a strong contraction (its
        derivative is of order ``tau / k``, about 1e-3), so a few iterations reach ``tol``.
        """
        qa = self.true.check_joints(q)
        if self.compliance is None:
            return qa.copy()
        q_link = qa.copy()
        for _ in range(max_iter):
            new = qa + self._deflection_at_link(q_link)
            step = float(np.max(np.abs(new - q_link))) if new.size else 0.0
            q_link = new
            if step <= tol:
                break
        return q_link

    def deflection(self, q: ArrayLike) -> Array:
        """Joint deflection ``q_link - q`` (N, n) at encoder angles ``q`` [rad]."""
        qa = self.true.check_joints(q)
        return self.link_angles(qa) - qa

    def true_pose(self, q: ArrayLike) -> Array:
        """True tool poses ``T_base_tool`` (N, 4, 4) at encoder angles ``q`` [m]."""
        return forward_kinematics(self.true, self.link_angles(q))

    def deflection_displacement(self, q: ArrayLike) -> Array:
        """Tool displacement (N, 6) caused by compliance, ``(dp [m], dphi [rad])``."""
        qa = self.true.check_joints(q)
        return pose_error(self.true_pose(qa), forward_kinematics(self.true, qa))

    # -- acquisition ----------------------------------------------------------------------
    def measure(
        self,
        q: ArrayLike,
        rng: RNGLike = None,
        *,
        system: MeasurementSystem | None = None,
        registration: ArrayLike | None = None,
        ids: Sequence[str] | None = None,
    ) -> Dataset:
        """Command encoder angles ``q`` and measure the tool (sec. 4.1.2, first method).

        The dataset holds the encoder readings ``q + noise`` and the measured poses
        ``T_reg @ T_true`` with the system's noise, where ``T_reg`` is ``registration``
        (default: a fresh draw of ``system.draw_registration``).

        Parameters
        ----------
        q : array_like, shape (N, n)
            Commanded encoder angles [rad].
        rng : numpy Generator, int or None
        system : MeasurementSystem, optional
            Default :attr:`measurement`.
        registration : array_like, shape (4, 4), optional
            This session's registration error.
        ids : sequence of str, optional
        """
        gen = np.random.default_rng(rng)
        sysm = self.measurement if system is None else system
        qa = self.true.check_joints(q)
        T_reg = self._registration(sysm, registration, gen)
        T = sysm.corrupt(T_reg @ self.true_pose(qa), gen)
        q_read = qa + gen.normal(0.0, 1.0, qa.shape) * self.joint_noise_std
        return Dataset(q=q_read, T=T, ids=None if ids is None else tuple(ids))

    def place(
        self,
        targets: ArrayLike,
        seed: ArrayLike,
        rng: RNGLike = None,
        *,
        system: MeasurementSystem | None = None,
        registration: ArrayLike | None = None,
        ids: Sequence[str] | None = None,
    ) -> tuple[Dataset, NDArray[np.bool_]]:
        """Put the tool at target poses and record the encoders (sec. 4.1.2, second method).

        The tool is forced (by a fixture, or jogged until the measurement system reads the
        target, sec. 5.1) into the targets, so the *dataset* poses are the targets and the
        *true* poses differ from them by the system's error: for a motion-capture system
        ``T_true = T_reg^-1 T_target`` with noise. The link angles reaching the true poses
        come from inverse kinematics of the geometric truth (on the branch of ``seed``, slot
        after slot, or from each slot's own seed); the encoders read
        ``q_link - tau(q_link) / k`` plus noise.

        Parameters
        ----------
        targets : array_like, shape (m, 4, 4)
            Target tool poses in the frame the system reports [m].
        seed : array_like, shape (n,) or (m, n)
            Seed of slot 1 (slots solved in order) or one seed per slot [rad].
        rng : numpy Generator, int or None
        system : MeasurementSystem, optional
            Default :attr:`measurement`.
        registration : array_like, shape (4, 4), optional
            This session's registration error (default: a fresh draw).
        ids : sequence of str, optional

        Returns
        -------
        dataset : Dataset
            Only the reached targets.
        reached : ndarray of bool, shape (m,)
        """
        gen = np.random.default_rng(rng)
        sysm = self.measurement if system is None else system
        Tt = np.array(targets, dtype=np.float64)
        if Tt.ndim == 2:
            Tt = Tt[None]
        if Tt.ndim != 3 or Tt.shape[1:] != (4, 4):
            raise ValueError(f"targets: expected shape (m, 4, 4), got {Tt.shape}")
        T_reg = self._registration(sysm, registration, gen)
        T_true = sysm.corrupt(invert_transform(T_reg) @ Tt, gen)
        seeds = np.asarray(seed, dtype=np.float64)
        per_slot = seeds.ndim == 2 and seeds.shape[0] == Tt.shape[0] and Tt.shape[0] > 1
        ik = inverse_kinematics(self.true, T_true, seeds, sequential=not per_slot, rng=gen)
        ok = ik.success
        q_link = ik.q[ok]
        q_enc = q_link - self._deflection_at_link(q_link)
        q_read = q_enc + gen.normal(0.0, 1.0, q_enc.shape) * self.joint_noise_std
        keep = None if ids is None else tuple(i for i, o in zip(ids, ok, strict=True) if o)
        return Dataset(q=q_read, T=Tt[ok], ids=keep), ok

    @staticmethod
    def _registration(
        system: MeasurementSystem, registration: ArrayLike | None, gen: np.random.Generator
    ) -> Array:
        if registration is not None:
            T = np.asarray(registration, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"registration: expected shape (4, 4), got {T.shape}")
            return T
        return system.draw_registration(gen)


def virtual_robot(
    nominal: Robot, config: SimulationConfig | None = None, rng: RNGLike = None
) -> VirtualRobot:
    """Draw a virtual robot: the nominal model with manufacturing errors, and the config's
    compliance, encoder noise and measurement system.

    Parameters
    ----------
    nominal : Robot
    config : SimulationConfig, optional
        Default :class:`SimulationConfig` (non-geometric errors on).
    rng : numpy Generator, int or None
        Only the geometric errors are drawn here; noise is drawn at each measurement.
    """
    cfg = SimulationConfig() if config is None else config
    true = perturb_parameters(nominal, cfg.manufacturing, rng)
    return VirtualRobot(
        nominal=nominal,
        true=true,
        compliance=cfg.compliance,
        joint_noise_std=cfg.joint_noise_std,
        measurement=cfg.measurement,
    )
