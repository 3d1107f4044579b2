"""An intruder on the robot's bus, as an outsider would write one: eclipse-zenoh, rosbags and our bus/msg/ .msg
files, nothing of ours. It tries to take the arm: a liveliness token under its own name, an EpisodeEvent START
naming itself the controller, an e-stop reset, then ArmCommand MODE_JOINTS and BaseCommand MODE_VELOCITY with
itself as the source (on its own command keys, as docs/security.md describes), repeated for a while.

usage: intruder.py --msg-dir bus/msg --endpoint tcp/127.0.0.1:PORT [--name NAME] [--ca CA --cert C --key K]
  [--try-open-only]

Prints one JSON line: {"opened": bool, "error": str|null, "published": N}. With a certificate it connects
over TLS (mutual TLS when --cert/--key are given; tcp/ becomes tls/); without, over what --endpoint says.
"""

import argparse
import dataclasses
import json
import pathlib
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

ROBOT = "tidybot"
# Joint 1 turned 0.3 rad from the Gen3's home posture: within what the arm daemon accepts in one step.
JOINTS = [0.3, 0.2618, 3.1416, -2.2689, 0.0, 0.9599, 1.5708]


def load_typestore(msg_dir: pathlib.Path):
    store = get_typestore(Stores.EMPTY)
    types = {}
    for path in sorted(msg_dir.rglob("*.msg")):
        rel = path.relative_to(msg_dir).with_suffix("")
        types.update(get_types_from_msg(path.read_text(), "/".join(rel.parts)))
    store.register(types)
    return store


def config_for(args) -> zenoh.Config:
    endpoint = args.endpoint
    conf = {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "listen": {"endpoints": []},
        "connect": {"endpoints": [endpoint], "timeout_ms": 3000, "exit_on_failure": True},
    }
    if args.ca:
        conf["connect"]["endpoints"] = [endpoint.replace("tcp/", "tls/", 1)]
        tls = {"root_ca_certificate": args.ca, "verify_name_on_connect": False}
        if args.cert:
            tls.update(
                {"connect_certificate": args.cert, "connect_private_key": args.key, "enable_mtls": True}
            )
        conf["transport"] = {"link": {"tls": tls}}
    return zenoh.Config.from_json5(json.dumps(conf))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--msg-dir", type=pathlib.Path, required=True)
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--name", default="intruder")
    ap.add_argument("--ca")
    ap.add_argument("--cert")
    ap.add_argument("--key")
    ap.add_argument("--try-open-only", action="store_true")
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    store = load_typestore(args.msg_dir)
    try:
        session = zenoh.open(config_for(args))
    except Exception as e:  # noqa: BLE001 (zenoh raises its own ZError)
        print(json.dumps({"opened": False, "error": str(e), "published": 0}))
        return
    if args.try_open_only:
        print(json.dumps({"opened": True, "error": None, "published": 0}))
        session.close()
        return

    types = store.types
    Header = types["std_msgs/msg/Header"]
    Time = types["builtin_interfaces/msg/Time"]
    now = time.time()
    header = Header(stamp=Time(sec=int(now), nanosec=int((now % 1) * 1e9)), frame_id="base_link")

    def put(key, msgtype, msg):
        payload = store.serialize_cdr(msg, msgtype)
        session.put(f"{ROBOT}/{key}", bytes(payload), encoding=f"application/cdr;{msgtype}")

    token = session.liveliness().declare_token(f"{ROBOT}/alive/{args.name}")
    EpisodeEvent = types["tidybot_msgs/msg/EpisodeEvent"]
    start = EpisodeEvent(header=header, kind=0, episode_index=0, task="lift_cube", seed=0,
                         controller=args.name, success=False, detail="")
    EStop = types["tidybot_msgs/msg/EStop"]
    estop_fields = {f.name for f in dataclasses.fields(EStop)}
    reset = EStop(**{k: v for k, v in {"header": header, "engaged": False, "source": args.name,
                                          "reason": "intruder"}.items() if k in estop_fields})
    Pose = types["geometry_msgs/msg/Pose"]
    Point = types["geometry_msgs/msg/Point"]
    Quaternion = types["geometry_msgs/msg/Quaternion"]
    ArmCommand = types["tidybot_msgs/msg/ArmCommand"]
    command = ArmCommand(header=header, mode=1, source=args.name,
                         tool_pose=Pose(position=Point(x=0.0, y=0.0, z=0.0),
                                        orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                         joints=np.array(JOINTS, dtype=np.float64), gripper=1.0)
    BaseCommand = types["tidybot_msgs/msg/BaseCommand"]
    drive = BaseCommand(header=header, mode=1, source=args.name,
                        target=np.array([0.2, 0.0, 0.0], dtype=np.float64))
    published = 0
    time.sleep(0.3)  # the token reaches the daemons first: they follow only a controller that is alive
    deadline = time.time() + args.seconds
    next_start = 0.0
    while time.time() < deadline:
        if time.time() >= next_start:  # again and again, as a determined intruder would
            put("episode/event", "tidybot_msgs/msg/EpisodeEvent", start)
            put("estop/reset", "tidybot_msgs/msg/EStop", reset)
            published += 2
            next_start = time.time() + 0.5
        put(f"arm/cmd/{args.name}", "tidybot_msgs/msg/ArmCommand", command)
        put(f"base/cmd/{args.name}", "tidybot_msgs/msg/BaseCommand", drive)
        published += 2
        time.sleep(0.02)
    token.undeclare()
    session.close()
    print(json.dumps({"opened": True, "error": None, "published": published}))


if __name__ == "__main__":
    main()
