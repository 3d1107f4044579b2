"""The base's physics for Phoenix 6 simulation (CTR_TARGET=Simulation): what the motors' torque currents do
to a rigid base on four casters, fed back to the simulated TalonFX and CANcoder devices as rotor and steer
readings, as a WPILib robot's simulationPeriodic feeds its devices' sim state.

Each rotor follows J w' = Kt I - b w from the torque current its controller applies (Kraken X60 torque
constant; rotor plus reflected load inertia). The casters of a rigid base cannot all go their own way, so
the rates that gives are projected onto the nearest body twist (`casters.twist_of`) and every joint then
moves as that twist makes it (rolling without slip). The true pose is integrated from that twist: the
driver's odometry, read back through the devices, can be checked against it.
"""

import math

import numpy as np

import casters

TORQUE_CONSTANT = 0.0194  # Nm/A, Kraken X60 with FOC
# Rotor plus reflected load (kg m^2): a quarter of a 60 kg base through the drive train, the caster fork
# through the steer train; viscous friction at the rotor (Nm s/rad).
DRIVE_INERTIA = 7e-4
STEER_INERTIA = 2e-4
FRICTION = 2e-5
SUPPLY_VOLTS = 12.0
TWO_PI = 2.0 * math.pi


class CasterBasePlant:
    """Steps the simulated steer and drive motors and steer encoders, and keeps the true pose."""

    def __init__(self, steer_motors, drive_motors, encoders):
        self.steer_motors, self.drive_motors, self.encoders = steer_motors, drive_motors, encoders
        self.steer = np.zeros(casters.CASTERS)  # steer angles (rad)
        self.steer_rotor = np.zeros(casters.CASTERS)  # rotor angles (rad)
        self.drive_rotor = np.zeros(casters.CASTERS)
        self.steer_rotor_rate = np.zeros(casters.CASTERS)  # rad/s
        self.drive_rotor_rate = np.zeros(casters.CASTERS)
        self.pose = np.zeros(3)  # the truth, in the odometry frame the driver starts in
        self.twist = np.zeros(3)
        self._write()

    def step(self, dt: float):
        """Advances the physics by dt (s) under the torque currents the controllers apply now."""
        steer_current = np.array([m.sim_state.torque_current for m in self.steer_motors])
        drive_current = np.array([m.sim_state.torque_current for m in self.drive_motors])
        free_steer = self._rotor_after(self.steer_rotor_rate, steer_current, STEER_INERTIA, dt)
        free_drive = self._rotor_after(self.drive_rotor_rate, drive_current, DRIVE_INERTIA, dt)
        steer_rate, wheel_rate = casters.joints_of_motors(free_steer, free_drive)
        self.twist = casters.twist_of(self.steer, steer_rate, wheel_rate)
        steer_rate, wheel_rate = casters.joint_rates(self.steer, self.twist)
        self.steer_rotor_rate, self.drive_rotor_rate = casters.motor_rates(steer_rate, wheel_rate)
        self.steer += steer_rate * dt
        self.steer_rotor += self.steer_rotor_rate * dt
        self.drive_rotor += self.drive_rotor_rate * dt
        self.pose = casters.integrate_pose(self.pose, self.twist, dt)
        self._write()

    @staticmethod
    def _rotor_after(rate, current, inertia, dt):
        return rate + dt * (TORQUE_CONSTANT * current - FRICTION * rate) / inertia

    def _write(self):
        for motors, angle, rate in [
            (self.steer_motors, self.steer_rotor, self.steer_rotor_rate),
            (self.drive_motors, self.drive_rotor, self.drive_rotor_rate),
        ]:
            for motor, a, w in zip(motors, angle, rate):
                motor.sim_state.set_supply_voltage(SUPPLY_VOLTS)
                motor.sim_state.set_raw_rotor_position(a / TWO_PI)
                motor.sim_state.set_rotor_velocity(w / TWO_PI)
        steer_rate = self.steer_rotor_rate / casters.STEER_RATIO
        for encoder, a, w in zip(self.encoders, self.steer, steer_rate):
            encoder.sim_state.set_supply_voltage(SUPPLY_VOLTS)
            # The absolute sensor reads within one turn, as the magnet does.
            encoder.sim_state.set_raw_position(math.remainder(a / TWO_PI, 1.0))
            encoder.sim_state.set_velocity(w / TWO_PI)
