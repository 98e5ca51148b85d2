"""Robot parameter sets and the arm's kinematics.

Kinematics (an assumption: the paper gives no link-1 length).  Inner and outer arm are equal,
L1 = L2 = l3 = 0.19 m (Table 1's l3), and the belts keep the end-effector on the radial line, so
with beta the angle between inner arm and radial line the wrist sits at r = 2 L cos(beta) and the
angle between outer arm and end-effector centerlines is phi = beta (phi = 0 fully extended,
phi = 90 deg folded).  The R motor turns beta through gear ratio N_R:
theta_R = N_R (pi/2 - beta), so r = 2 L sin(theta_R / N_R).

Every number that is not in the paper is a calibrated free parameter, listed with its reason in
docs/calibration.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from sim_backend.physics.arm import IDENTIFIED, TABLE1, ArmGeometry, BeltParams

#: Sec. 4.2: the tooth span of the second pulley pair, in R-motor encoder counts.
PAPER_TOOTH_SPAN_COUNTS = 571.0
#: Sec. 4.2: "All four robots show the maximum power in 565 encoder counts" (Fig. 8).
PAPER_DOMINANT_PERIOD_COUNTS = 565.0
#: Sec. 6.1: settling threshold.
PAPER_SETTLING_THRESHOLD_MM = 0.12
#: Sec. 6.1: "16 arm extension positions with equal position displacement set at 0.015 inches".
PAPER_POSITIONS = 16
PAPER_POSITION_STEP_IN = 0.015
#: Sec. 6.2: throughput basis.
PAPER_WAFERS_PER_HOUR = 120.0

ENCODER_COUNTS_PER_REV = 4000  # 1000-line quadrature encoders (calibrated assumption)
COUNTS_PER_RAD = ENCODER_COUNTS_PER_REV / (2 * math.pi)
#: R-axis scale at the sweep centre, the spec's example ``counts_per_inch``.
COUNTS_PER_INCH = 4736.0
SWEEP_CENTER_M = 0.30  # wrist radius of the test station


#: Rated speed of both motors: 3000 rpm, the usual rating of the AC servo class whose peak torque
#: is ~3 N m (e.g. Yaskawa Sigma II SGMSH, User's Manual ch. 8: rated 3000 rpm, maximum 5000).
#: Set, not from the paper (which names no motor); docs/calibration.md, "Ratings".
RATED_SPEED_RAD_S = 3000.0 * 2 * math.pi / 60
#: Amplifier peak torque, the +-32767 DAC full scale of the servo card (set; docs/calibration.md).
PEAK_TORQUE_NM = 3.2
#: Shortest zero-to-peak torque ramp the servo card can command: one 1 ms loop period (the card
#: updates its torque command once per period, so a faster ramp is a step). Sets the rated jerk.
TORQUE_RISE_S = 1e-3


@dataclass(frozen=True)
class MotorParams:
    """One motor + amplifier + transmission, at the motor shaft."""

    #: kg m^2: rotor plus the rigid parts not in Eq. (5) (column, inner arm), the plant's motor;
    #: the Eq. (5) arm's own inertia through the gear is ``ratings.reflected_inertia``.
    inertia: float
    viscous: float  # N m s/rad
    coulomb_nm: float  # N m, dry friction at the motor (an effect, 0 = off)
    torque_limit_nm: float  # amplifier peak torque
    gear_ratio: float  # motor rad per joint rad
    rated_speed_rad_s: float = RATED_SPEED_RAD_S
    torque_rise_s: float = TORQUE_RISE_S


@dataclass(frozen=True)
class Effects:
    """Switchable effects beyond Eq. (5). Zero strength = off."""

    tooth_strength_nm: float = 0.0  # R-motor torque ripple amplitude (Sec. 4.2)
    tooth_period_counts: float = PAPER_TOOTH_SPAN_COUNTS
    tooth_phase_rad: float = 0.0
    arm_coulomb_nm: tuple[float, float] = (0.0, 0.0)  # dry friction on q1, q2 (Eq. 4's M_i)
    cubic_stiffness: float = 0.0  # kappa: belt torque k q (1 + kappa q^2), rad^-2
    extra_mode_hz: float = 0.0  # an unmodelled resonance (column / inner-arm belts)
    extra_mode_damping: float = 0.02
    extra_mode_gain: float = 0.0  # rad of extra-mode deflection per (rad/s^2) of T-joint accel
    laser_noise_mm: float = 0.0  # white noise on the laser (standard deviation)
    encoder_noise_counts: float = 0.0  # standard deviation, rounded to whole counts

    @property
    def arm_nonlinear(self) -> bool:
        return any(self.arm_coulomb_nm) or self.cubic_stiffness != 0.0


@dataclass(frozen=True)
class RobotParams:
    name: str
    geometry: ArmGeometry
    belts: BeltParams
    motor_t: MotorParams
    motor_r: MotorParams
    link_m: float = TABLE1.l3  # L1 = L2
    laser_radius_m: float = 0.30  # lever arm turning theta_ee into mm (spec example)
    #: The laser's beam direction from the tangential (T) direction towards the radial (R) one
    #: (set: the paper gives no fixture geometry; 45 deg lets both motors' tracking errors reach
    #: the laser, docs/calibration.md).
    laser_beam_rad: float = math.pi / 4
    counts_per_rad: float = COUNTS_PER_RAD
    effects: Effects = field(default_factory=Effects)
    description: str = ""

    # --- kinematics ---------------------------------------------------------------------
    def r_motor_rad(self, wrist_radius_m: float) -> float:
        """R-motor angle for a wrist radius: theta_R = N_R asin(r / 2L)."""
        s = wrist_radius_m / (2 * self.link_m)
        if not 0.0 <= s < 1.0:
            raise ValueError(f"wrist radius {wrist_radius_m} m outside the reach [0, {2 * self.link_m}) m")
        return self.motor_r.gear_ratio * math.asin(s)

    def phi(self, r_motor_rad: float) -> float:
        """phi = beta = pi/2 - theta_R / N_R (rad)."""
        return math.pi / 2 - r_motor_rad / self.motor_r.gear_ratio

    def wrist_radius(self, r_motor_rad: float) -> float:
        return 2 * self.link_m * math.sin(r_motor_rad / self.motor_r.gear_ratio)

    def counts_per_inch(self, r_motor_rad: float) -> float:
        """Local R scale: counts per inch of wrist travel at ``r_motor_rad``."""
        dr_dtheta = (
            2 * self.link_m * math.cos(r_motor_rad / self.motor_r.gear_ratio) / self.motor_r.gear_ratio
        )
        return self.counts_per_rad / dr_dtheta * 0.0254

    def with_effects(self, **kw) -> RobotParams:
        return replace(self, effects=replace(self.effects, **kw))


def _r_gear_for_scale() -> float:
    """N_R that makes the R scale at the sweep centre equal COUNTS_PER_INCH."""
    # counts/m = cpr N_R / (2 L cos(asin(r/2L)))  =>  N_R = counts/m * 2 L cos(.) / cpr
    c = math.cos(math.asin(SWEEP_CENTER_M / (2 * TABLE1.l3)))
    return COUNTS_PER_INCH / 0.0254 * 2 * TABLE1.l3 * c / COUNTS_PER_RAD


N_T = 50.0
N_R = _r_gear_for_scale()

#: Robot1: the paper's identified belts (Sec. 3.2) on Table 1's arm.
ROBOT1 = RobotParams(
    name="robot1",
    geometry=TABLE1,
    belts=IDENTIFIED,
    motor_t=MotorParams(
        inertia=5.0e-5, viscous=1e-5, coulomb_nm=0.0, torque_limit_nm=PEAK_TORQUE_NM, gear_ratio=N_T
    ),
    motor_r=MotorParams(
        inertia=6.7e-5, viscous=1e-5, coulomb_nm=0.0, torque_limit_nm=PEAK_TORQUE_NM, gear_ratio=N_R
    ),
    effects=Effects(tooth_strength_nm=0.02),
    description="Table 1 arm with the identified c1, c2, k1, k2 of Sec. 3.2",
)

#: The old Robot2, kept as ``scara paperfit``'s baseline: the same arm with belts *guessed* to be
#: worn and slacker (stiffness x0.8, damping x0.45, tooth ripple x1.5); not fitted to anything.
ROBOT2_GUESS = replace(
    ROBOT1,
    name="robot2",
    belts=IDENTIFIED.scaled(damping=0.45, stiffness=0.8),
    effects=Effects(tooth_strength_nm=0.03),
    description="guessed worn belts: stiffness x0.8, damping x0.45, tooth ripple x1.5",
)

#: Robot2: the fitted arm.  ``scara paperfit`` re-identified the belts' damping and stiffness
#: factors and the tooth ripple on Table 2's Robot2 original and smoother rows (its PID rows held
#: out); these are its values (docs/calibration.md: chosen with those rows in view).
ROBOT2_FIT = {"damping_scale": 0.1, "stiffness_scale": 1.6, "tooth_strength_nm": 0.0424}
ROBOT2 = replace(
    ROBOT1,
    name="robot2",
    belts=IDENTIFIED.scaled(damping=ROBOT2_FIT["damping_scale"], stiffness=ROBOT2_FIT["stiffness_scale"]),
    effects=Effects(tooth_strength_nm=ROBOT2_FIT["tooth_strength_nm"]),
    description="fitted by scara paperfit to Table 2's Robot2 original and smoother rows: belt damping "
    "x0.1, stiffness x1.6, tooth ripple 0.0424 N m",
)

ROBOTS = {"robot1": ROBOT1, "robot2": ROBOT2}


def get_robot(name: str) -> RobotParams:
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r} (robots: {', '.join(ROBOTS)})") from None
