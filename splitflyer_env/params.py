"""Physical parameters of the SplitFlyer, in one place, each with its source.

"Paper" is Bai, Tan & Chirarattananon, *SplitFlyer: a Modular Quadcopter that Disassembles
into Two Flying Robots* (``shared/paper``); section names refer to it. Values the paper does not
give carry their derivation or identification source on the line beside them.

Conventions (SI units throughout):

* Body frame of a bicopter: origin at its centre of mass, ``z_b`` along the thrust, the two
  propellers at ``l_i = sigma_i * l * e_2`` (paper, Eq. drag_torque): propeller index 0 has
  ``sigma = +1``, index 1 has ``sigma = -1``.
* ``spin_dir`` is the paper's delta: +1 for Bicopter-CW (propellers 1, 3), -1 for Bicopter-CCW
  (propellers 2, 4). The reaction torque of each propeller is ``delta * c * f`` about ``z_b``.
* Rotor drag: ``drag_h`` and ``drag_v`` are **per propeller** (f_d,i = -diag(D_h, D_h, D_v) v_i).
  Summed over the two propellers the yaw equilibrium is ``c m g = 2 D_h l^2 Omega_z*``; the paper's
  Eq. (attitude_equilibrium) has no factor 2 because it reads D_h as the two-propeller sum. We use
  the per-propeller convention everywhere (code, tests, ``omega_z_star``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import libm

GRAVITY = 9.81  # m/s^2, standard gravity (rounded as in the Crazyflie firmware)

# Target relaxed-hover spin used to identify drag_h: paper, Fig. quadexpBidata2 ("Omega_z ~ 35 rad/s").
PAPER_RELAXED_HOVER_SPIN = 35.0  # rad/s
_C_CRAZYFLIE = 0.005964552  # m, crazyflie-firmware platform_defaults_cf2.h THRUST2TORQUE
_MODULE_MASS = 0.0260  # kg, paper "SplitFlyer prototypes": bicopter total mass 26.0 g
_ARM = 0.060  # m, paper "SplitFlyer prototypes": propellers 120 mm apart


def _drag_h_for_spin(omega: float, c: float = _C_CRAZYFLIE, m: float = _MODULE_MASS) -> float:
    """Per-propeller D_h that makes the two-propeller yaw equilibrium c m g = 2 D_h l^2 omega."""
    return c * m * GRAVITY / (2.0 * _ARM**2 * omega)


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")


def _check_nonnegative(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if value < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")


def check_physical_inertia(what: str, moments) -> None:
    """ValueError unless the principal moments ``moments`` (3,) can belong to a rigid body.

    A mass distribution has second moments S_k = int r_k^2 dm >= 0 and principal moments
    I_x = S_y + S_z, I_y = S_x + S_z, I_z = S_x + S_y, so each moment must be positive and no
    larger than the sum of the other two (equality: a planar body). Checked with a relative
    tolerance of 1e-12 so that an exactly planar body passes.
    """
    m = [float(v) for v in moments]
    for k, v in zip(("I_xx", "I_yy", "I_zz"), m):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{what}: principal moment {k} must be positive and finite, got {v!r} (moments {m})")
    names = ("I_xx", "I_yy", "I_zz")
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        if m[a] > (m[b] + m[c]) * (1.0 + 1e-12):
            raise ValueError(
                f"{what} is not a physical rigid body: {names[a]} = {m[a]:.6g} > {names[b]} + {names[c]} = "
                f"{m[b] + m[c]:.6g} kg m^2 (moments {m}; each principal moment must not exceed the sum of the other two)"
            )


def second_moments(inertia) -> np.ndarray:
    """(S_x, S_y, S_z) = (int x^2 dm, int y^2 dm, int z^2 dm) of principal moments (I_xx, I_yy, I_zz)."""
    ix, iy, iz = (float(v) for v in inertia)
    return 0.5 * np.array([iy + iz - ix, ix + iz - iy, ix + iy - iz])


def scale_mass_distribution(inertia, factors) -> tuple[float, float, float]:
    """Principal moments after scaling the mass distribution's second moment along each body axis.

    ``factors`` (3,) multiply (S_x, S_y, S_z) (see :func:`second_moments`): stretching the mass
    distribution along x, y, z. Any positive factors give a physical body (the triangle
    inequalities hold by construction); equal factors scale the inertia as a whole.
    """
    sx, sy, sz = second_moments(inertia) * np.asarray(factors, dtype=float)
    return (float(sy + sz), float(sx + sz), float(sx + sy))


@dataclass(frozen=True)
class BicopterParams:
    """One two-propeller module (Bicopter-CW or Bicopter-CCW).

    Attributes (SI units):
        mass: kg.
        arm_length: l, distance of each propeller from the centre of mass, m.
        inertia: principal moments (I_xx, I_yy, I_zz) about the body axes, kg m^2.
        torque_coeff: c, reaction-torque / thrust ratio of a propeller, m.
        drag_h: horizontal linear rotor-drag coefficient per propeller, N s/m.
        drag_v: vertical (axial) linear rotor-drag coefficient per propeller, N s/m.
        motor_tau: first-order time constant from thrust command to thrust, s.
        max_thrust: saturation of each motor's thrust, N.
        spin_dir: delta, +1 for Bicopter-CW, -1 for Bicopter-CCW.
        prop_radius: propeller radius (used by the ground-effect model), m.
        foot_radius, foot_depth: the four contact feet sit at radius ``foot_radius`` in the
            body x-y plane at 45, 135, 225, 315 deg and ``foot_depth`` below the CoM, m.
        gravity: m/s^2.

    Rotor constants used only by the optional effects of :class:`PhysicsModel` (off in the
    paper's model):

        rotor_inertia: I_r, spin-axis inertia of one propeller + motor rotor, kg m^2.
        thrust_coeff: k_f, thrust f = k_f omega_r^2 of one rotor, N / (rad/s)^2.
        motor_lag_ratio: tau_down / tau_up of the asymmetric motor lag; the two time constants
            keep the mean ``motor_tau`` (see :attr:`motor_tau_up`, :attr:`motor_tau_down`).
    """

    mass: float = _MODULE_MASS  # paper "SplitFlyer prototypes": 26.0 g
    arm_length: float = _ARM  # paper "SplitFlyer prototypes": propellers 120 mm apart
    inertia: tuple[float, float, float] = (6.0e-5, 5.5e-5, 11.3e-5)  # paper: 6.0/5.5/11.3e4 g mm^2 (CAD)
    torque_coeff: float = _C_CRAZYFLIE  # crazyflie-firmware THRUST2TORQUE (not in the paper)
    drag_h: float = field(default_factory=lambda: _drag_h_for_spin(PAPER_RELAXED_HOVER_SPIN))  # identified: Omega_z* = 35 rad/s
    drag_v: float = 0.020  # calibrated: paper's Eq. condition with its ~1 s xi lag needs l^2 D_v > I_d/(1 s) -> D_v > 0.016; blade-element bare prop 0.0085 (PARAMETERS.md), airframe adds
    motor_tau: float = 0.020  # Crazyflie coreless motor: sim_cf 12.5 ms up / 25 ms down, drone-models 30 ms; mid value
    max_thrust: float = 0.22  # chosen: thrust-to-weight 1.73 (bicopter) / 1.63 (quad), 7x20 motor + 55 mm prop vs CF 0.1625 N for 7x16 + 46 mm
    spin_dir: int = 1  # paper delta_i: +1 Bicopter-CW, -1 Bicopter-CCW
    prop_radius: float = 0.0275  # paper "SplitFlyer prototypes": propeller radius 27.5 mm
    foot_radius: float = 0.050  # modelling choice: contact feet under the frame, inside the 60 mm arm
    foot_depth: float = 0.020  # modelling choice: feet 20 mm below the CoM
    gravity: float = GRAVITY  # m/s^2, standard gravity as in the Crazyflie firmware
    rotor_inertia: float = 7.5e-8  # PARAMETERS.md: 0.35 g 55 mm prop as a rod m R^2/3 = 8.8e-8, ~25 % less for tapered blades, + 7x20 rotor ~1e-8; mid of 5e-8..1e-7
    thrust_coeff: float = 5.889e-8  # Crazyflie kf 3.16e-10 N/RPM^2 (gym-pybullet-drones cf2x.urdf) x (55/46)^4 prop scaling = 6.46e-10 N/RPM^2; hover 1472 rad/s
    motor_lag_ratio: float = 2.0  # sim_cf crazyflie.xacro: timeConstantDown / timeConstantUp = 25 ms / 12.5 ms

    def __post_init__(self) -> None:
        for name in ("mass", "arm_length", "motor_tau", "max_thrust", "prop_radius", "gravity", "thrust_coeff",
                     "motor_lag_ratio"):
            _check_positive(name, getattr(self, name))
        for name in ("torque_coeff", "drag_h", "drag_v", "foot_radius", "foot_depth", "rotor_inertia"):
            _check_nonnegative(name, getattr(self, name))
        inertia = tuple(float(v) for v in np.asarray(self.inertia, dtype=float).reshape(-1))
        if len(inertia) != 3:
            raise ValueError(f"inertia must have 3 principal moments, got {self.inertia!r}")
        for k, v in zip(("I_xx", "I_yy", "I_zz"), inertia):
            _check_positive(f"inertia {k}", v)
        check_physical_inertia("BicopterParams inertia", inertia)
        object.__setattr__(self, "inertia", inertia)
        if self.spin_dir not in (1, -1):
            raise ValueError(f"spin_dir must be +1 (CW) or -1 (CCW), got {self.spin_dir!r}")

    # ----------------------------------------------------------------- constructors
    @classmethod
    def cw(cls, **overrides) -> BicopterParams:
        """Bicopter-CW (delta = +1, propellers 1 and 3 of the quadcopter)."""
        return cls(spin_dir=1, **overrides)

    @classmethod
    def ccw(cls, **overrides) -> BicopterParams:
        """Bicopter-CCW (delta = -1, propellers 2 and 4 of the quadcopter)."""
        return cls(spin_dir=-1, **overrides)

    def replace(self, **changes) -> BicopterParams:
        return dataclasses.replace(self, **changes)

    # ----------------------------------------------------------------- derived
    @property
    def name(self) -> str:
        return "Bicopter-CW" if self.spin_dir == 1 else "Bicopter-CCW"

    @property
    def weight(self) -> float:
        return self.mass * self.gravity

    @property
    def omega_z_star(self) -> float:
        """Relaxed-hover yaw rate (rad/s, signed by delta): delta c m g / (2 D_h l^2).

        Per-propeller drag convention (see module docstring); infinite if ``drag_h == 0``.
        """
        if self.drag_h == 0:
            return math.copysign(math.inf, self.spin_dir)
        return self.spin_dir * self.torque_coeff * self.weight / (2.0 * self.drag_h * self.arm_length**2)

    @property
    def spin_up_time_constant(self) -> float:
        """Time constant of the yaw rate towards omega_z_star, I_zz / (2 D_h l^2), s."""
        return self.inertia[2] / (2.0 * self.drag_h * self.arm_length**2)

    @property
    def num_rotors(self) -> int:
        return 2

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia)

    @property
    def rotor_positions(self) -> np.ndarray:
        """(2, 3) body-frame propeller positions l_i = sigma_i l e_2, sigma = (+1, -1)."""
        return np.array([[0.0, self.arm_length, 0.0], [0.0, -self.arm_length, 0.0]])

    @property
    def rotor_sigma(self) -> np.ndarray:
        return np.array([1.0, -1.0])

    @property
    def rotor_dirs(self) -> np.ndarray:
        """(2,) reaction-torque sign delta of each propeller."""
        return np.full(2, float(self.spin_dir))

    @property
    def feet(self) -> np.ndarray:
        """(4, 3) body-frame contact points."""
        a = np.deg2rad([45.0, 135.0, 225.0, 315.0])
        r = self.foot_radius
        return np.stack([r * libm.cos(a), r * libm.sin(a), np.full(4, -self.foot_depth)], axis=1)

    @property
    def hover_thrust_per_motor(self) -> float:
        return self.weight / 2.0

    @property
    def motor_tau_up(self) -> float:
        """Asymmetric lag, thrust rising: 2 motor_tau / (1 + ratio) (mean of up and down = motor_tau), s."""
        return 2.0 * self.motor_tau / (1.0 + self.motor_lag_ratio)

    @property
    def motor_tau_down(self) -> float:
        """Asymmetric lag, thrust falling: ratio x :attr:`motor_tau_up`, s."""
        return 2.0 * self.motor_lag_ratio * self.motor_tau / (1.0 + self.motor_lag_ratio)

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at hover, sqrt(f_hover / k_f), rad/s."""
        return math.sqrt(self.hover_thrust_per_motor / self.thrust_coeff)


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class QuadParams:
    """The quadcopter built from a CW and a CCW module and the attachment mechanism.

    The quadcopter body frame has its origin at the combined centre of mass and its axes aligned
    with the CW module's. The CW module sits ``module_offset / 2`` above the geometric middle, the
    CCW module the same below, rotated by +90 deg about z (modules crossed at 90 deg, paper
    Fig. design B). The attachment is a point mass at the geometric middle.

    Motor order: 0, 1 = CW module's propellers (sigma +1, -1); 2, 3 = CCW module's (sigma +1, -1).
    """

    cw: BicopterParams = field(default_factory=BicopterParams.cw)
    ccw: BicopterParams = field(default_factory=BicopterParams.ccw)
    attachment_mass: float = 0.0031  # paper "SplitFlyer prototypes": 55.1 g incl. 3.1 g attachment
    module_offset: float = 0.045  # paper "Quadcopter Mode": modules 45 mm apart vertically
    cw_on_top: bool = True  # modelling choice: the paper does not say which module is on top

    def __post_init__(self) -> None:
        if self.cw.spin_dir != 1:
            raise ValueError(f"QuadParams.cw must be a CW module (spin_dir=+1), got spin_dir={self.cw.spin_dir}")
        if self.ccw.spin_dir != -1:
            raise ValueError(f"QuadParams.ccw must be a CCW module (spin_dir=-1), got spin_dir={self.ccw.spin_dir}")
        _check_nonnegative("attachment_mass", self.attachment_mass)
        _check_nonnegative("module_offset", self.module_offset)
        if self.cw.gravity != self.ccw.gravity:
            raise ValueError("both modules must use the same gravity")
        eig = np.linalg.eigvalsh(self.inertia_matrix)
        check_physical_inertia("QuadParams inertia derived from the modules (parallel-axis theorem; principal moments = eigenvalues)", eig)

    def replace(self, **changes) -> QuadParams:
        return dataclasses.replace(self, **changes)

    @property
    def gravity(self) -> float:
        return self.cw.gravity

    @property
    def mass(self) -> float:
        return self.cw.mass + self.ccw.mass + self.attachment_mass

    @property
    def weight(self) -> float:
        return self.mass * self.gravity

    @property
    def _geometric_positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h = 0.5 * self.module_offset * (1.0 if self.cw_on_top else -1.0)
        return np.array([0.0, 0.0, h]), np.array([0.0, 0.0, -h]), np.zeros(3)

    @property
    def com_geometric(self) -> np.ndarray:
        """Combined CoM in the geometric frame (origin midway between the modules)."""
        r_cw, r_ccw, r_att = self._geometric_positions
        return (self.cw.mass * r_cw + self.ccw.mass * r_ccw + self.attachment_mass * r_att) / self.mass

    @property
    def module_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Each module's CoM relative to the combined CoM, in the quad body frame, m."""
        r_cw, r_ccw, _ = self._geometric_positions
        com = self.com_geometric
        return r_cw - com, r_ccw - com

    @property
    def attachment_position(self) -> np.ndarray:
        return self._geometric_positions[2] - self.com_geometric

    @property
    def module_rotations(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation from each module's body frame to the quad body frame."""
        return np.eye(3), _rot_z(math.pi / 2)

    @property
    def inertia_matrix(self) -> np.ndarray:
        """Full inertia about the combined CoM by the parallel-axis theorem, kg m^2."""
        inertia = np.zeros((3, 3))
        for mod, r, rot in zip((self.cw, self.ccw), self.module_positions, self.module_rotations):
            inertia += rot @ mod.inertia_matrix @ rot.T + mod.mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
        r = self.attachment_position
        inertia += self.attachment_mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
        return inertia

    @property
    def num_rotors(self) -> int:
        return 4

    @property
    def rotor_positions(self) -> np.ndarray:
        """(4, 3) propeller positions in the quad body frame (motor order in the class docstring)."""
        out = []
        for mod, r, rot in zip((self.cw, self.ccw), self.module_positions, self.module_rotations):
            out.extend(r + rot @ lp for lp in mod.rotor_positions)
        return np.array(out)

    @property
    def rotor_dirs(self) -> np.ndarray:
        return np.array([1.0, 1.0, -1.0, -1.0])

    @property
    def torque_coeff(self) -> float:
        if self.cw.torque_coeff != self.ccw.torque_coeff:
            raise ValueError("per-module torque_coeff differs; use rotor_torque_coeffs")
        return self.cw.torque_coeff

    @property
    def arm_length(self) -> float:
        return self.cw.arm_length

    @property
    def max_thrust(self) -> float:
        return min(self.cw.max_thrust, self.ccw.max_thrust)

    @property
    def prop_radius(self) -> float:
        return self.cw.prop_radius

    @property
    def feet(self) -> np.ndarray:
        """Contact points: the lower module's feet, in the quad body frame."""
        lower, r, rot = (
            (self.ccw, self.module_positions[1], self.module_rotations[1])
            if self.cw_on_top
            else (self.cw, self.module_positions[0], self.module_rotations[0])
        )
        return r + lower.feet @ rot.T

    @property
    def hover_thrust_per_motor(self) -> float:
        return self.weight / 4.0

    def _module_mean(self, name: str) -> float:
        return 0.5 * (getattr(self.cw, name) + getattr(self.ccw, name))

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at the quadcopter's hover thrust (mean module k_f), rad/s."""
        return math.sqrt(self.hover_thrust_per_motor / self._module_mean("thrust_coeff"))


@dataclass(frozen=True)
class ContactParams:
    """Penalty ground contact at the feet (per foot), Coulomb friction regularised near v = 0."""

    stiffness: float = 200.0  # N/m per foot: 4 feet on 26 g -> 28 Hz, 0.3 mm static sink; resolved by RK4 at 1 kHz
    damping: float = 1.6  # N s/m per foot: damping ratio ~0.7 of the vertical contact mode of a module
    friction: float = 0.6  # Coulomb coefficient, plastic feet on floor (typical 0.5-0.7)
    friction_v_eps: float = 0.01  # m/s, regularisation speed of the friction law
    crash_speed: float = 1.0  # m/s, impact speed of a foot above which an impact is a crash (modelling choice)

    def __post_init__(self) -> None:
        for name in ("stiffness", "damping", "friction_v_eps", "crash_speed"):
            _check_positive(name, getattr(self, name))
        _check_nonnegative("friction", self.friction)


@dataclass(frozen=True)
class RateConfig:
    """Physics, ground-station and on-board rates (Hz); each must divide the physics rate.

    Paper "Experimental setup": position and attitude loops on the ground station at 100 Hz,
    on-board torque generation at 200 Hz. Physics default 1 kHz.
    """

    physics_hz: int = 1000  # chosen: resolves the 5.6 Hz spin cycle and 28 Hz contact modes with RK4
    control_hz: int = 100  # paper "Experimental setup": ground station at 100 Hz
    onboard_hz: int = 200  # paper "Experimental setup": on-board torque generation at 200 Hz

    def __post_init__(self) -> None:
        for name in ("physics_hz", "control_hz", "onboard_hz"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.physics_hz % self.onboard_hz or self.physics_hz % self.control_hz:
            raise ValueError(
                f"physics_hz={self.physics_hz} must be a multiple of onboard_hz={self.onboard_hz} "
                f"and control_hz={self.control_hz}"
            )
        if self.onboard_hz % self.control_hz:
            raise ValueError(f"onboard_hz={self.onboard_hz} must be a multiple of control_hz={self.control_hz}")

    @property
    def dt(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def substeps_per_control(self) -> int:
        return self.physics_hz // self.control_hz

    @property
    def substeps_per_onboard(self) -> int:
        return self.physics_hz // self.onboard_hz

    @property
    def onboard_per_control(self) -> int:
        return self.onboard_hz // self.control_hz


GROUND_EFFECT_MODELS = ("crazyflie_fit", "cheeseman_bennett")
CRAZYFLIE_GE_COEFF = 11.36859  # gym-pybullet-drones BaseAviary GND_EFF_COEFF: f (1 + k (R/4h)^2), h >= R (empirical Crazyflie fit)
AIR_DENSITY = 1.225  # kg/m^3: ISA sea-level standard atmosphere (downwash: momentum theory's rho)
WAKE_SPREAD_RATE = 0.094  # Pope (2000) Turbulent Flows, Table 5.1: round-jet half-velocity radius r_1/2 = S x (downwash wake)
CHEESEMAN_BENNETT_MIN_HEIGHT = 0.5  # z/R: Cheeseman & Bennett (1955) T_IGE/T_OGE = 1/(1-(R/4z)^2) held at z = R/2 below (x4/3; it diverges at R/4)
ROTOR_SPEED_BLEND_THRUST = 1e-3  # N, numerical: below this (0.8 % of hover) omega_r(f) leaves sqrt(f/k_f) (infinite slope at 0) for a C1 quadratic to 0: drag and rotor momentum stay smooth


@dataclass(frozen=True)
class PhysicsModel:
    """Which physical effects beyond the paper's idealised model the simulator includes.

    ``PhysicsModel.paper()`` (the default everywhere) is the paper's model as the simulator had
    it before these switches existed: every flag off, bit-identical trajectories.
    ``PhysicsModel.full()`` switches every effect on (ground effect with the classical law).
    Pass it to :class:`~splitflyer_env.sim.Simulator` (``physics=``), or to
    :class:`~splitflyer_env.rig.FlightRig`, which forwards it.

    Attributes:
        rotor_inertia: spinning-rotor angular momentum h_r = sum_i s_i I_r omega_i e_3 (rotor
            spin s_i = -delta_i, against the body's relaxed-hover spin; omega_i = sqrt(f_i/k_f)):
            the gyroscopic torque -Omega x h_r and the reaction -dh_r/dt of rotor acceleration
            (d omega_i/dt from the motor-lag state).
        rotor_speed_drag: rotor drag proportional to rotor speed, D_i = D (omega_i / omega_hover)
            = D sqrt(f_i / f_hover) (Foerster 2015's coefficients are per rad/s of rotor speed),
            normalised so that at hover D_i equals the calibrated ``drag_h`` / ``drag_v``: only
            the part that follows the thrust (cyclic modulation, climb, idle) changes.
        asymmetric_motor_lag: thrust rises with ``motor_tau_up`` and falls with
            ``motor_tau_down`` (sim_cf: 12.5 / 25 ms; here scaled to keep the mean ``motor_tau``)
            instead of one symmetric ``motor_tau``.
        ground_effect: thrust gain near the floor, by ``ground_effect_model``:
            ``"crazyflie_fit"`` f (1 + 11.37 (R/4h)^2), h >= R (gym-pybullet-drones' empirical
            small-rotor fit; x1.71 at h = R; the simulator's ``ground_effect=True`` of old) or
            ``"cheeseman_bennett"`` f / (1 - (R/4z)^2), z >= R/2 (classical image-rotor theory;
            x1.07 at z = R). h, z: height of each rotor above the floor.
        release_with_ground_effect: the launch platform lets go when the vertical force the body
            feels (thrust with ground effect) exceeds the weight, not the bare motor thrust.
        downwash: the rotor wake of one body pushes on the bodies below it (split modules, the
            robots of one arena): momentum theory's wake spreading as a turbulent round jet,
            felt through the rotor-drag law (:mod:`splitflyer_env.downwash`); a between-bodies
            effect, applied by :class:`~splitflyer_env.world.SplitFlyerWorld` once per control
            period (a single :class:`~splitflyer_env.sim.Simulator` body has nothing above it).
    """

    rotor_inertia: bool = False
    rotor_speed_drag: bool = False
    asymmetric_motor_lag: bool = False
    ground_effect: bool = False
    ground_effect_model: str = "crazyflie_fit"
    release_with_ground_effect: bool = False
    downwash: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "ground_effect_model":
                if v not in GROUND_EFFECT_MODELS:
                    raise ValueError(f"ground_effect_model must be one of {list(GROUND_EFFECT_MODELS)}, got {v!r}")
            elif not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"PhysicsModel.{f.name} must be a bool, got {v!r}")

    @classmethod
    def paper(cls) -> PhysicsModel:
        """The paper's idealised model (every extra effect off; no ground effect)."""
        return cls()

    @classmethod
    def report(cls) -> PhysicsModel:
        """The baseline report's model: the paper's idealised model with the ground effect on
        (Crazyflie fit), as the paper scenarios fly by default (take-off and landing near the floor)."""
        return cls(ground_effect=True)

    @classmethod
    def full(cls) -> PhysicsModel:
        """Every effect on, ground effect by Cheeseman-Bennett."""
        return cls(rotor_inertia=True, rotor_speed_drag=True, asymmetric_motor_lag=True, ground_effect=True,
                   ground_effect_model="cheeseman_bennett", release_with_ground_effect=True, downwash=True)

    def replace(self, **changes) -> PhysicsModel:
        return dataclasses.replace(self, **changes)

    @classmethod
    def parse(cls, value) -> PhysicsModel:
        """An env's ``physics=`` argument: ``"paper"`` (:meth:`paper`), ``"report"`` (:meth:`report`),
        ``"full"`` (:meth:`full`) or a :class:`PhysicsModel` (as given); anything else raises
        ``ValueError`` listing them."""
        if isinstance(value, cls):
            return value
        if isinstance(value, str) and value in PHYSICS_MODEL_NAMES:
            return getattr(cls, value)()
        raise ValueError(f"physics must be one of {list(PHYSICS_MODEL_NAMES)} or a PhysicsModel, got {value!r}")


PHYSICS_MODEL_NAMES = ("paper", "report", "full")  # the named models an env's physics= argument accepts


def parameter_table() -> str:
    """Markdown table of every physical constant with its value and the source beside it in code.

    The source column is read from the comment next to each default in this file, so the
    table and the code cannot disagree.
    """
    import inspect
    import re

    rows = ["| class | parameter | value | source |", "|---|---|---|---|"]
    for cls in (BicopterParams, QuadParams, ContactParams, RateConfig):
        src = inspect.getsource(cls)
        comments = dict(re.findall(r"^\s{4}(\w+): [^=\n]+=.*?#\s*(.+)$", src, flags=re.M))
        inst = cls()
        for f in dataclasses.fields(cls):
            value = getattr(inst, f.name)
            if isinstance(value, (BicopterParams,)):
                continue
            if isinstance(value, float):
                value = f"{value:.6g}"
            elif isinstance(value, tuple):
                value = ", ".join(f"{v:.6g}" for v in value)
            rows.append(f"| {cls.__name__} | `{f.name}` | {value} | {comments.get(f.name, '').strip()} |")
    b, q = BicopterParams.cw(), QuadParams()
    derived = [
        ("BicopterParams", "omega_z_star", f"{b.omega_z_star:.4g} rad/s", "derived: delta c m g / (2 D_h l^2), per-propeller drag"),
        ("BicopterParams", "spin_up_time_constant", f"{b.spin_up_time_constant:.3g} s", "derived: I_zz / (2 D_h l^2)"),
        ("QuadParams", "mass", f"{q.mass * 1e3:.4g} g", "derived: two modules + attachment"),
        ("QuadParams", "inertia (diag)", ", ".join(f"{v:.4g}" for v in np.diag(q.inertia_matrix)) + " kg m^2", "derived: parallel-axis theorem, modules crossed at 90 deg"),
        ("both", "thrust-to-weight", f"{2 * b.max_thrust / b.weight:.2f} (bicopter), {4 * b.max_thrust / q.weight:.2f} (quad)", "derived from max_thrust"),
    ]
    rows += [f"| {c} | `{n}` | {v} | {s} |" for c, n, v, s in derived]
    # constants of the optional PhysicsModel effects (module level), source from the comment beside each
    module_src = inspect.getsource(inspect.getmodule(BicopterParams))
    for name in ("CRAZYFLIE_GE_COEFF", "CHEESEMAN_BENNETT_MIN_HEIGHT", "ROTOR_SPEED_BLEND_THRUST", "AIR_DENSITY",
                 "WAKE_SPREAD_RATE"):
        m = re.search(rf"^{name} = ([^#\n]+)#\s*(.+)$", module_src, flags=re.M)
        rows.append(f"| PhysicsModel | `{name}` | {m.group(1).strip()} | {m.group(2).strip()} |")
    h_r = 2 * b.rotor_inertia * b.hover_rotor_speed
    rows += [f"| {c} | `{n}` | {v} | {s} |" for c, n, v, s in [
        ("BicopterParams", "motor_tau_up, motor_tau_down", f"{b.motor_tau_up * 1e3:.3g}, {b.motor_tau_down * 1e3:.3g} ms",
         "derived (PhysicsModel.asymmetric_motor_lag): sim_cf's 1:2 ratio, mean kept at motor_tau"),
        ("BicopterParams", "hover_rotor_speed", f"{b.hover_rotor_speed:.4g} rad/s", "derived: sqrt(m g / 2 / k_f)"),
        ("BicopterParams", "hover induced velocity", f"{math.sqrt(b.weight / 2 / (2 * AIR_DENSITY * math.pi * b.prop_radius ** 2)):.3g} m/s",
         "derived: momentum theory sqrt(T / (2 rho pi R^2)), T = m g / 2 (PhysicsModel.downwash: the wake leaves at twice it)"),
        ("BicopterParams", "rotor momentum at hover", f"{h_r:.3g} N m s = {h_r / (b.inertia[2] * b.omega_z_star):.1%} of I_z Omega*",
         "derived: 2 I_r omega_hover (PhysicsModel.rotor_inertia)"),
    ]]
    return "\n".join(rows)


if __name__ == "__main__":
    # `import splitflyer_env` has imported this module already, so runpy warns before this runs
    raise SystemExit("the parameter table is printed by: python -m splitflyer_env.param_table")
