"""The driver's control loop against stand-ins for the CAN devices and the bus, for what Phoenix 6's
simulation cannot do: its simulated devices keep reporting whatever is fed to them (no supply voltage, a NaN
position), so losing the readings is only reachable here. Run by tests/base_driver.rs
(`python -m unittest base/phoenix6/test_control_loop.py`); needs numpy and the stack's Python packages, not
phoenix6.
"""

import pathlib
import sys
import types
import unittest

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import bus_link  # noqa: E402
import tidybot_base_driver as driver  # noqa: E402

STORE = bus_link.typestore()
BASE_STATE = STORE.types["tidybot_msgs/msg/BaseState"]
BASE_COMMAND = STORE.types["tidybot_msgs/msg/BaseCommand"]


class Casters:
    """Four casters at rest, pointing ahead, whose readings stop after `readings` periods."""

    def __init__(self, readings):
        self.left = readings
        self.driven, self.neutral_calls = [], 0

    def read(self):
        if self.left == 0:
            return None
        self.left -= 1
        return np.zeros(4), np.zeros(4), np.zeros(4)

    def drive(self, steer, twist):
        self.driven.append(np.array(twist))

    def neutral(self):
        self.neutral_calls += 1


class Sent:
    def __init__(self):
        self.messages = []

    def put(self, message):
        self.messages.append(message)


class Newest:
    """What the bus holds: the newest command and when it arrived."""

    def __init__(self):
        self.value, self.received, self.malformed = None, 0, 0

    def newest(self):
        return self.value


def loop_with(casters):
    args = driver.parse_args(["--router", "tcp/127.0.0.1:1", "--pki", "/nonexistent"])
    states, statuses, commands = Sent(), Sent(), Newest()
    loop = driver.ControlLoop(args, casters, None, commands, states, statuses, STORE, BASE_STATE, BASE_COMMAND)
    return loop, states, statuses, commands


def velocity(target, mode=None):
    return BASE_COMMAND(header=bus_link.stamp(STORE, 0, "odom"), mode=BASE_COMMAND.MODE_VELOCITY if mode is None
                        else mode, source="base", target=np.array(target, dtype=float))


class ControlLoopTest(unittest.TestCase):
    def test_lost_readings_stop_the_state_stream_and_the_motors_once_a_watchdog_has_passed(self):
        casters = Casters(readings=50)
        loop, states, statuses, commands = loop_with(casters)
        t = loop.last
        for _ in range(150):  # 0.6 s at 250 Hz: 0.2 s with readings, then 0.4 s without
            t += 0.004
            commands.value = (velocity([0.2, 0.0, 0.0]), t)
            loop.step(t)
        published = len(states.messages)
        self.assertGreater(published, 15)
        self.assertLessEqual(published, 21, "no state without a reading")
        lost = [m for m in statuses.messages if m.code == "readings_lost"]
        self.assertEqual(len(lost), 1, "said once per spell")
        self.assertEqual(lost[0].level, 2)
        # Neutral from the first period past the watchdog (0.25 s after the last reading) on.
        self.assertEqual(casters.neutral_calls, 150 - 50 - 63)
        self.assertEqual(loop.summary()["readings_lost"], 1)

    def test_commands_are_clamped_slewed_refused_when_not_numbers_and_dropped_by_the_watchdog(self):
        casters = Casters(readings=10_000)
        loop, _, _, commands = loop_with(casters)
        t = loop.last
        commands.value = (velocity([2.0, 0.0, 0.0]), t)
        for _ in range(250):  # 1 s
            t += 0.004
            loop.step(t)
            commands.value = (commands.value[0], t)
        speeds = [d[0] for d in casters.driven]
        self.assertAlmostEqual(max(speeds), 0.5, msg="clamped to the base's limit")
        self.assertLessEqual(max(np.diff(speeds)), 1.0 * 0.004 + 1e-9, "slewed at --max-accel")
        commands.value = (velocity([float("nan"), 0.0, 0.0]), t)
        for _ in range(200):
            t += 0.004
            loop.step(t)
        self.assertEqual(loop.command.refused, 1)
        self.assertAlmostEqual(casters.driven[-1][0], 0.0, msg="a NaN command brakes the base")
        stops = loop.command.watchdog_stops
        commands.value = (velocity([0.3, 0.0, 0.0]), t)
        for _ in range(175):  # 0.7 s without a new command: the watchdog (0.25 s), then braking at 1 m/s^2
            t += 0.004
            loop.step(t)
        self.assertEqual(loop.command.watchdog_stops, stops + 1)
        self.assertAlmostEqual(casters.driven[-1][0], 0.0, msg="the watchdog brakes the base")
        self.assertGreater(max(d[0] for d in casters.driven[-175:]), 0.2, "it drove until then")


if __name__ == "__main__":
    unittest.main()
