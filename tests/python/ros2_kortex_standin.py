"""A ROS 2 node on rmw_zenoh, written from rmw_zenoh's own source (rmw_zenoh_cpp/src/detail/
liveliness_utils.cpp, attachment_helpers.cpp, qos.cpp; rolling) with eclipse-zenoh, rosbags and xxhash,
nothing of ours but the .msg files of our own types. Two roles in one process:

- a ROS 2 tool: it discovers the robot's nodes and publishers through rmw_zenoh's graph tokens
  (liveliness get on @ros2_lv/<domain>/**), subscribes to the wrist image and the arm state at the data keys
  the tokens name, decodes them with rosbags and checks each sample's attachment (sequence number, source
  timestamp, and a GID that is XXH3-128 of the publisher's token);
- ros2_kortex's stand-in, in the namespace <ns>/hw/arm: a joint_state_broadcaster publishing
  sensor_msgs/JointState at 100 Hz, and two joint_trajectory_controllers whose commanded positions it takes
  as the joints' (an ideal position loop).

usage: ros2_kortex_standin.py --msg-dir bus/msg --endpoint tcp/127.0.0.1:PORT --ca CA --cert C --key K
  [--domain 0] [--robot tidybot] [--seconds S]

Prints one JSON line: what it found and received.
"""

import argparse
import json
import pathlib
import struct
import threading
import time

import xxhash
import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

# Type hashes ROS 2 generates for these (a ROS 2 node has them compiled in, from rosidl).
JOINT_STATE_HASH = "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
TRAJECTORY_HASH = "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e"
ARM_JOINTS = [f"joint_{i}" for i in range(1, 8)]
FINGER = "finger_joint"
# The Gen3's home posture (factory degrees 0, 15, 180, -130, 0, 55, 90).
HOME = [0.0, 0.26179939, 3.14159265, -2.26892803, 0.0, 0.95993109, 1.57079633]


def load_typestore(msg_dir: pathlib.Path):
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for path in sorted((msg_dir / "tidybot_msgs").rglob("*.msg")):
        rel = path.relative_to(msg_dir).with_suffix("")
        types.update(get_types_from_msg(path.read_text(), "/".join(rel.parts)))
    store.register(types)
    return store


def config_for(args) -> zenoh.Config:
    conf = {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "listen": {"endpoints": []},
        "connect": {"endpoints": [args.endpoint.replace("tcp/", "tls/", 1)], "timeout_ms": 5000},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": args.ca,
                    "connect_certificate": args.cert,
                    "connect_private_key": args.key,
                    "enable_mtls": True,
                    "verify_name_on_connect": False,
                }
            }
        },
    }
    return zenoh.Config.from_json5(json.dumps(conf))


# --- rmw_zenoh's names (liveliness_utils.cpp) ------------------------------------------------------------
def mangle(name: str) -> str:
    return name.replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


def qos_part(depth: int) -> str:
    # reliable, volatile, keep_last are rmw_zenoh's defaults (qos.cpp): only the depth differs.
    return f"::,{depth}:,:,:,,"


def entity_token(domain, zid, nid, eid, kind, namespace, node, topic=None, dds_type=None, hsh=None, depth=10):
    parts = ["@ros2_lv", str(domain), zid, str(nid), str(eid), kind, "%", mangle(namespace), mangle(node)]
    if topic is not None:
        parts += [mangle(topic), mangle(dds_type), mangle(hsh), qos_part(depth)]
    return "/".join(parts)


def data_key(domain, topic, dds_type, hsh) -> str:
    return f"{domain}/{topic.strip('/')}/{dds_type}/{hsh}"


def dds(type_name: str) -> str:
    pkg, _msg, name = type_name.split("/")
    return f"{pkg}::msg::dds_::{name}_"


def gid_of(token: str) -> bytes:
    # simplified_XXH3_128bits of the token; the low 64 bits then the high 64, little endian.
    h = xxhash.xxh3_128_intdigest(token.encode())
    return (h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")


def attachment(seq: int, gid: bytes) -> bytes:
    # zenoh-ext: int64, int64, then the 16-byte array as a sequence (its length as a varint first).
    return struct.pack("<qqB", seq, time.time_ns(), 16) + gid


def parse_token(key: str):
    p = key.split("/")
    if len(p) < 9 or p[0] != "@ros2_lv":
        return None
    entity = {"domain": int(p[1]), "zid": p[2], "kind": p[5], "namespace": demangle(p[7]), "node": demangle(p[8])}
    if len(p) >= 13:
        entity.update({"topic": demangle(p[9]), "type": demangle(p[10]), "hash": demangle(p[11]), "token": key})
    return entity


def discover(session, domain, wanted_topics, timeout_s):
    """Every graph token of the domain, asked until the wanted publishers show up."""
    deadline = time.time() + timeout_s
    while True:
        entities = []
        for reply in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=2.0):
            if reply.ok is not None:
                e = parse_token(str(reply.ok.key_expr))
                if e:
                    entities.append(e)
        publishers = {e["topic"]: e for e in entities if e["kind"] == "MP"}
        if all(t in publishers for t in wanted_topics) or time.time() > deadline:
            return entities, publishers
        time.sleep(0.3)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--msg-dir", type=pathlib.Path, required=True)
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--ca", required=True)
    ap.add_argument("--cert", required=True)
    ap.add_argument("--key", required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--robot", default="tidybot")
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    store = load_typestore(args.msg_dir)
    session = zenoh.open(config_for(args))
    zid = str(session.info.zid())
    domain, ns = args.domain, f"/{args.robot}"
    summary = {"errors": []}
    lock = threading.Lock()

    # --- ros2_kortex's stand-in ---------------------------------------------------------------------------
    hw = f"{ns}/hw/arm"
    tokens = [session.liveliness().declare_token(entity_token(domain, zid, 0, 0, "NN", hw, "controller_manager"))]
    states_topic = f"{hw}/joint_states"
    states_token = entity_token(domain, zid, 0, 1, "MP", hw, "controller_manager", states_topic,
                                dds("sensor_msgs/msg/JointState"), JOINT_STATE_HASH)
    tokens.append(session.liveliness().declare_token(states_token))
    joints = {**dict(zip(ARM_JOINTS, HOME)), FINGER: 0.0}
    counts = {"arm_trajectories": 0, "gripper_trajectories": 0}

    def on_trajectory(counter):
        def take(sample):
            try:
                t = store.deserialize_cdr(bytes(sample.payload.to_bytes()), "trajectory_msgs/msg/JointTrajectory")
                positions = t.points[-1].positions
                with lock:
                    for name, q in zip(t.joint_names, positions):
                        if name in joints:
                            joints[name] = float(q)
                    counts[counter] += 1
            except Exception as e:  # noqa: BLE001 (a bad sample is counted, never fatal)
                summary["errors"].append(f"trajectory: {e}")
        return take

    subscriptions = []
    for eid, (controller, counter) in enumerate(
        [("joint_trajectory_controller", "arm_trajectories"), ("gripper_trajectory_controller", "gripper_trajectories")],
        start=2,
    ):
        topic = f"{hw}/{controller}/joint_trajectory"
        dds_type = dds("trajectory_msgs/msg/JointTrajectory")
        tokens.append(session.liveliness().declare_token(
            entity_token(domain, zid, 0, eid, "MS", hw, "controller_manager", topic, dds_type, TRAJECTORY_HASH)))
        subscriptions.append(session.declare_subscriber(
            data_key(domain, topic, dds_type, TRAJECTORY_HASH), on_trajectory(counter)))

    states_pub = session.declare_publisher(
        data_key(domain, states_topic, dds("sensor_msgs/msg/JointState"), JOINT_STATE_HASH))
    states_gid = gid_of(states_token)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    import numpy as np

    stop = threading.Event()

    def broadcast():
        seq = 1
        while not stop.is_set():
            now = time.time_ns()
            with lock:
                names = ARM_JOINTS + [FINGER]
                positions = [joints[n] for n in names]
            msg = JointState(
                header=Header(stamp=Time(sec=now // 10**9, nanosec=now % 10**9), frame_id=""),
                name=names,
                position=np.array(positions, dtype=np.float64),
                velocity=np.zeros(len(names)),
                effort=np.zeros(len(names)),
            )
            states_pub.put(bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState")),
                           attachment=attachment(seq, states_gid))
            seq += 1
            time.sleep(0.01)

    broadcaster = threading.Thread(target=broadcast, daemon=True)
    broadcaster.start()

    # --- a ROS 2 tool: discovery and subscriptions ------------------------------------------------------
    image_topic, arm_topic = f"{ns}/camera/wrist/image", f"{ns}/arm/state"
    entities, publishers = discover(session, domain, [image_topic, arm_topic], timeout_s=20.0)
    summary["nodes"] = sorted({f"{e['namespace']}/{e['node']}" for e in entities if e["kind"] == "NN"})
    summary["publishers"] = {t: e["type"] for t, e in publishers.items()}
    received = {image_topic: [], arm_topic: []}
    attachments = {"ok": 0, "bad": 0}
    gids = {gid_of(e["token"]): t for t, e in publishers.items()}

    def on_sample(topic, type_name):
        def take(sample):
            try:
                a = bytes(sample.attachment.to_bytes()) if sample.attachment is not None else b""
                seq, _stamp, length = struct.unpack("<qqB", a[:17]) if len(a) == 33 else (0, 0, 0)
                with lock:
                    if length == 16 and seq >= 0 and gids.get(a[17:]) == topic:
                        attachments["ok"] += 1
                    else:
                        attachments["bad"] += 1
                msg = store.deserialize_cdr(bytes(sample.payload.to_bytes()), type_name)
                with lock:
                    received[topic].append(msg)
            except Exception as e:  # noqa: BLE001
                summary["errors"].append(f"{topic}: {e}")
        return take

    for topic, type_name in [(image_topic, "sensor_msgs/msg/Image"), (arm_topic, "tidybot_msgs/msg/ArmState")]:
        e = publishers.get(topic)
        if e is None:
            summary["errors"].append(f"no publisher of {topic} in the graph")
            continue
        if e["type"] != dds(type_name):
            summary["errors"].append(f"{topic} carries {e['type']}")
        subscriptions.append(session.declare_subscriber(data_key(domain, topic, e["type"], e["hash"]),
                                                        on_sample(topic, type_name)))

    time.sleep(args.seconds)
    stop.set()
    broadcaster.join()
    with lock:
        images = received[image_topic]
        arm = received[arm_topic]
        summary.update({
            "images": len(images),
            "image_size": [int(images[-1].width), int(images[-1].height)] if images else None,
            "image_encoding": images[-1].encoding if images else None,
            "arm_states": len(arm),
            "arm_joints": [float(q) for q in arm[-1].position] if arm else None,
            "attachments": attachments,
            **counts,
            "joints": [joints[n] for n in ARM_JOINTS],
            "finger": joints[FINGER],
        })
    print(json.dumps(summary))
    for s in subscriptions:
        s.undeclare()
    session.close()


if __name__ == "__main__":
    main()
