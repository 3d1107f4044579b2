"""tidybot_base_driver: a TidyBot++ base (four powered casters, CTRE Phoenix 6 devices on CAN) on the robot's
bus, where `sim serve` stands in simulation: it publishes `<robot>/hw/base/state` (odometry, stamped with the
encoder reading's time) at --state-hz and drives the casters at --control-hz to the body-frame velocity of
the newest `<robot>/hw/base/cmd` from the base daemon.

Its own safety, a second line behind the base daemon's: speeds are clamped to the base's limits and changed
by at most --max-accel per second; a command that is not a finite velocity, or none for --watchdog-s, brings
the base to rest at that deceleration and holds it there (velocity control at zero); the devices disable
themselves when the driver stops feeding them (Phoenix's enable, fed for 0.1 s at a time); before the first
command the motors are neutral. Phoenix's diagnostics server (which would listen on every interface) stays
off.

--sim runs the same code against Phoenix 6's simulated devices (CTR_TARGET=Simulation) with the physics of
plant.py; nothing else changes. On a robot, with the robot's PKI (`stack pki init` issues the identity
`base_driver`, role driver; or `stack pki issue NAME --role driver` and --identity NAME), beside `bus router`:

    python3 tidybot_base_driver.py --router tcp/127.0.0.1:7447 --pki DIR [--ros2]

Prints one JSON line when it stops (SIGINT, SIGTERM or --seconds): counts, and in --sim the true pose.
"""

import argparse
import atexit
import json
import math
import os
import pathlib
import shutil
import signal
import sys
import tempfile
import time

import numpy as np

import bus_link
import casters

TWO_PI = 2.0 * math.pi
# Steer rates above this are a caster flipping round: the base waits for it (tidybot2 does the same).
FLIP_RATE = 4.0 * math.pi  # rad/s
STATUS_EVERY_S = 1.0


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--router", required=True, help="the robot's router, tcp/HOST:PORT (TLS is used)")
    ap.add_argument("--pki", type=pathlib.Path, required=True, help="the robot's PKI directory (ca.pem, nodes/)")
    ap.add_argument("--identity", default="base_driver", help="the driver's identity in the PKI (role driver)")
    ap.add_argument("--robot", default="tidybot")
    ap.add_argument("--ros2", action="store_true", help="rmw_zenoh's keys and graph, as the stack's --ros2")
    ap.add_argument("--ros-domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    ap.add_argument("--canbus", default="",
                    help="Phoenix 6 CAN bus: a SocketCAN interface (can0), a CANivore's name, '' for the default")
    ap.add_argument("--control-hz", type=float, default=250.0)
    ap.add_argument("--state-hz", type=float, default=100.0, help="the base daemon's control rate")
    ap.add_argument("--watchdog-s", type=float, default=0.25)
    ap.add_argument("--max-velocity", type=float, nargs=3, default=[0.5, 0.5, 1.57], metavar=("VX", "VY", "W"))
    ap.add_argument("--max-accel", type=float, nargs=3, default=[1.0, 1.0, 3.14], metavar=("AX", "AY", "AW"),
                    help="twice the daemon's: its profiles pass untouched, a jump does not")
    ap.add_argument("--connect-timeout-ms", type=int, default=10_000)
    ap.add_argument("--sim", action="store_true", help="Phoenix 6 simulation with the plant of plant.py")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: until a signal)")
    args = ap.parse_args(argv)
    for name in ["control_hz", "state_hz", "watchdog_s"]:
        if not (math.isfinite(getattr(args, name)) and getattr(args, name) > 0):
            ap.error(f"--{name.replace('_', '-')} must be a positive number")
    for name in ["max_velocity", "max_accel"]:
        if not all(math.isfinite(v) and v > 0 for v in getattr(args, name)):
            ap.error(f"--{name.replace('_', '-')} must be three positive numbers")
    return args


class Casters:
    """The base's eight TalonFX motors (2k-1 steers caster k, 2k drives it) and four CANcoders."""

    def __init__(self, phoenix6, canbus: str, simulated: bool, rate_hz: float):
        from phoenix6 import configs, controls, hardware

        self._phoenix6 = phoenix6
        canbus = phoenix6.CANBus(canbus)
        self.steer_motors = [hardware.TalonFX(2 * k - 1, canbus) for k in range(1, casters.CASTERS + 1)]
        self.drive_motors = [hardware.TalonFX(2 * k, canbus) for k in range(1, casters.CASTERS + 1)]
        self.encoders = [hardware.CANcoder(k, canbus) for k in range(1, casters.CASTERS + 1)]
        for steer, motor in [(True, m) for m in self.steer_motors] + [(False, m) for m in self.drive_motors]:
            config = configs.TalonFXConfiguration()
            # tidybot2's gains: a velocity loop in torque current (A per rps), damped on the steer motors
            # against caster flutter; the current limits bound the force the base can exert.
            config.slot0.k_p = 5.0
            config.slot0.k_d = 0.1 if steer else 0.0
            limit = 40.0 if steer else 10.0
            config.torque_current.peak_forward_torque_current = limit
            config.torque_current.peak_reverse_torque_current = -limit
            code = motor.configurator.apply(config)
            if not code.is_ok():
                raise RuntimeError(f"configuring TalonFX {motor.device_id}: {code}")
            motor.set_position(0)
        if not simulated:
            for motor in self.steer_motors + self.drive_motors:
                if not motor.get_is_pro_licensed().wait_for_update(0.5).value:
                    raise RuntimeError(f"TalonFX {motor.device_id} has no Phoenix Pro licence (FOC control needs it)")
        self._velocity = controls.VelocityTorqueCurrentFOC(0)
        self._neutral = controls.NeutralOut()
        self._steer_angle = [e.get_absolute_position() for e in self.encoders]
        self._steer_velocity = [m.get_velocity() for m in self.steer_motors]
        self._drive_velocity = [m.get_velocity() for m in self.drive_motors]
        self._signals = self._steer_angle + self._steer_velocity + self._drive_velocity
        # Every reading fresh at the control rate, not at Phoenix's default status rates.
        code = phoenix6.BaseStatusSignal.set_update_frequency_for_all(rate_hz, self._signals)
        if not code.is_ok():
            raise RuntimeError(f"setting the status rates: {code}")

    def read(self):
        """Steer angles, steer rates and wheel rates (rad, rad/s) of the four casters; None when Phoenix
        says the readings did not arrive fresh (CAN down, a device unpowered) or one is not a number."""
        code = self._phoenix6.BaseStatusSignal.refresh_all(self._signals)
        steer = TWO_PI * np.array([s.value for s in self._steer_angle])
        steer_motor = TWO_PI * np.array([s.value for s in self._steer_velocity])
        drive_motor = TWO_PI * np.array([s.value for s in self._drive_velocity])
        if not code.is_ok() or not np.all(np.isfinite(np.concatenate([steer, steer_motor, drive_motor]))):
            return None
        steer_rate, wheel_rate = casters.joints_of_motors(steer_motor, drive_motor)
        return steer, steer_rate, wheel_rate

    def drive(self, steer: np.ndarray, twist: np.ndarray):
        """Velocity setpoints for a body twist at these steer angles."""
        steer_motor, drive_motor = casters.motor_rates(*casters.joint_rates(steer, twist))
        self._phoenix6.unmanaged.feed_enable(0.1)
        for motor, rate in zip(self.steer_motors + self.drive_motors, np.concatenate([steer_motor, drive_motor])):
            motor.set_control(self._velocity.with_velocity(rate / TWO_PI))

    def neutral(self):
        for motor in self.steer_motors + self.drive_motors:
            motor.set_control(self._neutral)


class CommandFilter:
    """The newest accepted command, within the base's limits, reached at most at the acceleration limit."""

    def __init__(self, max_velocity, max_accel, watchdog_s: float, velocity_mode: int):
        self.max_velocity, self.max_accel = np.array(max_velocity), np.array(max_accel)
        self.watchdog_s, self.velocity_mode = watchdog_s, velocity_mode
        self.twist = np.zeros(3)
        self.engaged = False  # motors driven: from the first accepted command on
        self.refused = 0
        self.watchdog_stops = 0
        self._seen = None
        self._valid = False
        self._timed_out = True

    def update(self, newest, now: float, dt: float) -> np.ndarray:
        """The twist to drive now, given the newest command (message, arrival time) or None."""
        wanted = np.zeros(3)
        if newest is not None:
            message, arrived = newest
            if message is not self._seen:
                self._seen = message
                target = np.asarray(message.target, dtype=float)
                self._valid = bool(message.mode == self.velocity_mode and np.all(np.isfinite(target)))
                self.refused += not self._valid
                self.engaged |= self._valid
            fresh = now - arrived <= self.watchdog_s
            if fresh and self._valid:
                wanted = np.clip(np.asarray(message.target, dtype=float), -self.max_velocity, self.max_velocity)
                self._timed_out = False
            elif not fresh and not self._timed_out:
                self._timed_out = True
                self.watchdog_stops += 1
        step = self.max_accel * dt
        self.twist = self.twist + np.clip(wanted - self.twist, -step, step)
        return self.twist


def main(argv):
    args = parse_args(argv)
    # Phoenix reads its target when it loads.
    os.environ["CTR_TARGET"] = "Simulation" if args.sim else "Hardware"
    if args.sim:
        # Simulated devices persist their state in ./ctre_sim: each run starts from new devices in a
        # directory of its own, removed at the end, not wherever the driver was started.
        args.pki = args.pki.resolve()
        sim_dir = tempfile.mkdtemp(prefix="tidybot-phoenix-sim-")
        atexit.register(shutil.rmtree, sim_dir, True)
        os.chdir(sim_dir)
    import phoenix6
    from phoenix6 import unmanaged

    # Before the first device: otherwise Phoenix serves diagnostics on 0.0.0.0:1250 to anyone.
    unmanaged.set_phoenix_diagnostics_start_time(-1)
    store = bus_link.typestore()
    BaseState = store.types["tidybot_msgs/msg/BaseState"]
    BaseCommand = store.types["tidybot_msgs/msg/BaseCommand"]
    import zenoh

    session = zenoh.open(bus_link.tls_client_config(args.router, args.pki, args.identity, args.connect_timeout_ms))
    names = bus_link.Names(session, store, args.robot, args.identity, args.ros_domain if args.ros2 else None)
    state_pub = bus_link.Publisher(names, "hw/base/state", "tidybot_msgs/msg/BaseState")
    status_pub = bus_link.Publisher(names, f"status/{args.identity}", "tidybot_msgs/msg/Status")
    commands = bus_link.NewestMessage(names, "hw/base/cmd", "tidybot_msgs/msg/BaseCommand")
    base = Casters(phoenix6, args.canbus, args.sim, args.control_hz)
    plant = None
    if args.sim:
        import plant as plant_model

        plant = plant_model.CasterBasePlant(base.steer_motors, base.drive_motors, base.encoders)
    alive = session.liveliness().declare_token(f"{args.robot}/alive/{args.identity}")
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))

    loop = ControlLoop(args, base, plant, commands, state_pub, status_pub, store, BaseState, BaseCommand)
    period = 1.0 / args.control_hz
    start = time.monotonic()
    while not stopping and not (args.seconds > 0 and time.monotonic() - start >= args.seconds):
        now = time.monotonic()
        loop.step(now)
        time.sleep(max(0.0, period - (time.monotonic() - now)))
    base.neutral()
    alive.undeclare()
    names.undeclare()
    session.close()
    print(json.dumps(loop.summary()), flush=True)
    return 0


class ControlLoop:
    """One period at a time: read the casters, integrate odometry, drive the filtered command, report."""

    def __init__(self, args, base, plant, commands, state_pub, status_pub, store, BaseState, BaseCommand):
        self.args, self.base, self.plant, self.commands = args, base, plant, commands
        self.state_pub, self.status_pub, self.store, self.BaseState = state_pub, status_pub, store, BaseState
        self.command = CommandFilter(args.max_velocity, args.max_accel, args.watchdog_s, BaseCommand.MODE_VELOCITY)
        self.pose = np.zeros(3)
        self.counts = {"loops": 0, "states": 0, "overruns": 0, "caster_flips": 0, "bad_readings": 0,
                       "readings_lost": 0}
        self.max_period_s = 0.0
        self.lost_since = None
        self.last = self.next_state = self.next_status = time.monotonic()

    def step(self, now: float):
        dt, self.last = now - self.last, now
        if self.counts["loops"]:
            self.max_period_s = max(self.max_period_s, dt)
            self.counts["overruns"] += dt > 2.0 / self.args.control_hz
        self.counts["loops"] += 1
        if self.plant is not None:
            self.plant.step(dt)
        readings = self.base.read()
        read_ns = time.time_ns()
        wanted = self.command.update(self.commands.newest(), now, dt)
        if readings is None:
            self._without_readings(now)
        else:
            self.lost_since = None
            steer, steer_rate, wheel_rate = readings
            twist = casters.twist_of(steer, steer_rate, wheel_rate)
            self.pose = casters.integrate_pose(self.pose, twist, dt)
            if np.max(np.abs(steer_rate)) > FLIP_RATE:
                self.counts["caster_flips"] += 1
                wanted = self.command.twist = twist.copy()  # no faster until the caster has come round
            if self.command.engaged:
                self.base.drive(steer, wanted)
            else:
                self.base.neutral()
            if now >= self.next_state:
                self.next_state = max(self.next_state + 1.0 / self.args.state_hz, now)
                self._publish_state(now, read_ns, twist)
        if now >= self.next_status:
            self.next_status += STATUS_EVERY_S
            self.status_pub.put(bus_link.status(self.store, self.args.identity, 0, "base_driver_counts",
                                                "counts since start", self.summary()))

    def _without_readings(self, now: float):
        """Nothing to steer by or to report: no new setpoints; after a watchdog's time the motors go neutral
        (said once per spell, as an error); the daemon sees the state stream stop."""
        self.counts["bad_readings"] += 1
        if self.lost_since is None:
            self.lost_since, self.lost_reported = now, False
        if now - self.lost_since > self.args.watchdog_s:
            self.base.neutral()
            if not self.lost_reported:
                self.lost_reported = True
                self.counts["readings_lost"] += 1
                self.status_pub.put(bus_link.status(
                    self.store, self.args.identity, 2, "readings_lost",
                    "no fresh readings from the casters' devices: motors neutral",
                    {"seconds": round(now - self.lost_since, 3)}))

    def _publish_state(self, now: float, read_ns: int, twist: np.ndarray):
        newest = self.commands.newest()
        age = now - newest[1] if newest else 1e9
        fresh = age <= self.args.watchdog_s
        self.state_pub.put(self.BaseState(
            header=bus_link.stamp(self.store, read_ns, "odom"),
            pose=self.pose.astype(np.float64),
            velocity=casters.world_velocity(self.pose, twist).astype(np.float64),
            target=self.pose.astype(np.float64),
            command_age_s=float(min(age, 1e9)),
            mode=self.BaseState.MODE_VELOCITY if fresh else self.BaseState.MODE_IDLE,
        ))
        self.counts["states"] += 1

    def summary(self):
        summary = dict(self.counts)
        summary.update({
            "commands": self.commands.received,
            "malformed_commands": self.commands.malformed,
            "refused_commands": self.command.refused,
            "watchdog_stops": self.command.watchdog_stops,
            "max_period_ms": round(1e3 * self.max_period_s, 3),
            "odometry": [round(float(v), 5) for v in self.pose],
        })
        if self.plant is not None:
            summary["true_pose"] = [round(float(v), 5) for v in self.plant.pose]
        return summary


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
