"""Kinematics of a TidyBot++ base: four powered casters, each a steer motor and a drive motor whose wheel
trails its steer axis by an offset (the "powered caster vehicle" model).

Geometry and gear ratios are those of ../../shared/spec/robot.md section 6 (tidybot2's constants.py and
base_controller.py for the Kinova build). Derivation, per caster with steer angle phi (c = cos phi,
s = sin phi), steer axis h = (h_x, h_y) and wheel offset b = (b_x, b_y) in the caster frame: the contact
point is p = h + R(phi) b; its velocity is the body's at p plus phi' R(phi) (-b_y, b_x). Rolling without
slip means the velocity along the wheel's axle n = (-s, c) is zero and along its heading e = (c, s) is
r theta' (theta the wheel angle), which gives, for a body twist (vx, vy, w) in the base frame:

    phi'   = ( s vx - c vy - w (c h_x + s h_y + b_x)) / b_x
    theta' = ( c vx + s vy + w (s h_x - c h_y - b_y) - b_y phi') / r

The two constraints per caster, read the other way, are eight linear equations in the three unknowns of the
twist: odometry is their least-squares solution, in metres per second.
"""

import math

import numpy as np

# Steer axes from the base's centre (m), casters 1..4 (front left, front right, rear right, rear left in
# tidybot2's numbering and wiring: motor 2k-1 steers caster k, motor 2k drives it, CANcoder k reads its
# steer angle).
H_X = 0.190150 * np.array([1.0, 1.0, -1.0, -1.0])
H_Y = 0.170150 * np.array([-1.0, 1.0, 1.0, -1.0])
B_X = -0.014008  # the wheel trails its steer axis (m)
B_Y = -0.003753  # and sits this far beside it (m)
WHEEL_RADIUS = 0.0508  # m
STEER_RATIO = 32.0 / 15.0 * 60.0 / 10.0
DRIVE_STAGE_1 = 50.0 / 14.0
DRIVE_STAGE_2 = 19.0 / 25.0
WHEEL_STAGE = 45.0 / 15.0
DRIVE_RATIO = DRIVE_STAGE_1 * DRIVE_STAGE_2 * WHEEL_STAGE
# Steering turns the wheel too: the drive gear train runs through the steer axis.
STEER_TO_WHEEL = STEER_RATIO * DRIVE_STAGE_2 * WHEEL_STAGE
CASTERS = 4


def joint_rates(steer: np.ndarray, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steer and wheel rates (rad/s) of the four casters for a body twist (vx, vy m/s, w rad/s)."""
    s, c = np.sin(steer), np.cos(steer)
    vx, vy, w = twist
    steer_rate = (s * vx - c * vy - w * (c * H_X + s * H_Y + B_X)) / B_X
    wheel_rate = (c * vx + s * vy + w * (s * H_X - c * H_Y - B_Y) - B_Y * steer_rate) / WHEEL_RADIUS
    return steer_rate, wheel_rate


def twist_of(steer: np.ndarray, steer_rate: np.ndarray, wheel_rate: np.ndarray) -> np.ndarray:
    """The body twist that best explains the casters' measured rates (least squares, m/s)."""
    s, c = np.sin(steer), np.cos(steer)
    # Across the axle: -s vx + c vy + w (c h_x + s h_y + b_x) = -b_x phi'.
    across = np.stack([-s, c, c * H_X + s * H_Y + B_X], axis=1)
    # Along the heading: c vx + s vy + w (s h_x - c h_y - b_y) = r theta' + b_y phi'.
    along = np.stack([c, s, s * H_X - c * H_Y - B_Y], axis=1)
    a = np.vstack([across, along])
    y = np.concatenate([-B_X * steer_rate, WHEEL_RADIUS * wheel_rate + B_Y * steer_rate])
    return np.linalg.lstsq(a, y, rcond=None)[0]


def motor_rates(steer_rate: np.ndarray, wheel_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotor rates (rad/s) of the steer and drive motors that give these joint rates."""
    steer_motor = STEER_RATIO * steer_rate
    drive_motor = DRIVE_STAGE_1 * steer_rate - DRIVE_RATIO * wheel_rate
    return steer_motor, drive_motor


def joints_of_motors(steer_motor: np.ndarray, drive_motor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint rates (or angles) from rotor rates (or angles): the inverse of `motor_rates`."""
    steer = steer_motor / STEER_RATIO
    wheel = steer_motor / STEER_TO_WHEEL - drive_motor / DRIVE_RATIO
    return steer, wheel


def integrate_pose(pose: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """The odometry pose (x, y, theta) after moving with a body twist for dt (midpoint heading)."""
    heading = pose[2] + 0.5 * twist[2] * dt
    c, s = math.cos(heading), math.sin(heading)
    return pose + dt * np.array([c * twist[0] - s * twist[1], s * twist[0] + c * twist[1], twist[2]])


def world_velocity(pose: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """A body twist as (vx, vy) in the odometry frame and w."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([c * twist[0] - s * twist[1], s * twist[0] + c * twist[1], twist[2]])
