"""The driver's side of the robot's bus: one Zenoh client session to the robot's router over mutual TLS
with an identity of the robot's PKI, our keys (`<robot>/hw/base/...`), ROS 2 CDR payloads (our
tidybot_msgs, read from bus/msg with rosbags) and the attachment every publisher of the stack writes
(rmw_zenoh's layout: sequence number, source time, a 16-byte publisher id), so the base daemon counts this
driver's losses as it counts the simulator's.

In ROS 2 mode (`Names(ros2_domain=N)`, as the stack's `--ros2`) topics travel on rmw_zenoh's data keys
(`<domain>/<robot>/hw/base/state/tidybot_msgs::msg::dds_::BaseState_/RIHS01_<hash>`, the hash as rosbags
computes it from the .msg files) and the node, its publishers and its subscription declare rmw_zenoh's graph
tokens, each publisher's id the XXH3-128 of its token, as rmw_zenoh_cpp's liveliness_utils.cpp builds them.
"""

import json
import os
import pathlib
import struct
import threading
import time

import xxhash
import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MESSAGE_DIR = pathlib.Path(__file__).resolve().parents[2] / "bus" / "msg"


def typestore(msg_dir: pathlib.Path = MESSAGE_DIR):
    """ROS 2's standard types and ours."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    ours = {}
    for path in sorted((msg_dir / "tidybot_msgs").rglob("*.msg")):
        name = "/".join(path.relative_to(msg_dir).with_suffix("").parts)
        ours.update(get_types_from_msg(path.read_text(), name))
    store.register(ours)
    return store


def tls_client_config(router: str, pki: pathlib.Path, identity: str, connect_timeout_ms: int) -> zenoh.Config:
    """A client of `router` (tcp/ or tls/HOST:PORT) authenticating as `identity` of the PKI in `pki`: no
    scouting, no listening, TLS both ways, retried until the router is up or the timeout passes."""
    node = pki / "nodes" / identity
    for path in [pki / "ca.pem", node / "cert.pem", node / "key.pem"]:
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (issue the identity: stack pki issue {identity} --role driver)")
    settings = {
        "mode": "client",
        "connect": {
            "endpoints": [router.replace("tcp/", "tls/", 1)],
            "timeout_ms": connect_timeout_ms,
            "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2},
        },
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": {
            "root_ca_certificate": str(pki / "ca.pem"),
            "connect_certificate": str(node / "cert.pem"),
            "connect_private_key": str(node / "key.pem"),
            "enable_mtls": True,
            # The router's certificate names its identity, not a host: the CA is what is checked.
            "verify_name_on_connect": False,
        }}},
    }
    return zenoh.Config.from_json5(json.dumps(settings))


def _mangle(name: str) -> str:
    return name.replace("/", "%")


class Names:
    """Where a key's samples travel, and in ROS 2 mode the graph tokens that announce them."""

    # rmw_zenoh's token of the default QoS (reliable, volatile, keep last 10: qos.cpp).
    QOS = "::,10:,:,:,,"

    def __init__(self, session, store, robot: str, node: str, ros2_domain=None):
        self.session, self.store, self.robot, self.node = session, store, robot, node
        self.domain = ros2_domain
        self._tokens = []
        self._next_entity = 1
        if self.domain is not None:
            self._tokens.append(session.liveliness().declare_token(self._prefix(0, "NN")))

    def _prefix(self, entity: int, kind: str) -> str:
        zid = str(self.session.info.zid())
        return "/".join(["@ros2_lv", str(self.domain), zid, "0", str(entity), kind, "%",
                         _mangle(f"/{self.robot}"), _mangle(self.node)])

    def topic(self, key: str, type_name: str, kind: str):
        """The key expression of `<robot>/<key>` carrying `type_name`, and its publisher id (16 bytes):
        declared as a publisher (`MP`) or subscription (`MS`) in ROS 2 mode."""
        if self.domain is None:
            return f"{self.robot}/{key}", os.urandom(16)
        pkg, _msg, name = type_name.split("/")
        dds_type, hsh = f"{pkg}::msg::dds_::{name}_", self.store.hash_rihs01(type_name)
        token = "/".join([self._prefix(self._next_entity, kind), _mangle(f"/{self.robot}/{key}"),
                          _mangle(dds_type), _mangle(hsh), self.QOS])
        self._next_entity += 1
        self._tokens.append(self.session.liveliness().declare_token(token))
        h = xxhash.xxh3_128_intdigest(token.encode())
        gid = (h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")
        return f"{self.domain}/{self.robot}/{key}/{dds_type}/{hsh}", gid

    def undeclare(self):
        for token in self._tokens:
            token.undeclare()


class Publisher:
    """Publishes one message type on one of our keys, with the stack's attachment."""

    def __init__(self, names: Names, key: str, type_name: str):
        key_expr, self._id = names.topic(key, type_name, "MP")
        self._publisher = names.session.declare_publisher(key_expr)
        self._store, self._type = names.store, type_name
        self._seq = 0

    def put(self, message):
        payload = self._store.serialize_cdr(message, self._type)
        # zenoh-ext's serialisation of (i64 sequence, i64 source time in ns, [u8; 16] as a sequence).
        attachment = struct.pack("<qqB", self._seq, time.time_ns(), 16) + self._id
        self._seq += 1
        self._publisher.put(bytes(payload), attachment=attachment)


class NewestMessage:
    """Keeps the newest message decoded from a key, when it arrived (monotonic s), and what could not be
    decoded: a malformed sample is counted and dropped, never raised into Zenoh's callback thread."""

    def __init__(self, names: Names, key: str, type_name: str):
        self._lock = threading.Lock()
        self._newest = None
        self.received = 0
        self.malformed = 0
        self._store, self._type = names.store, type_name
        key_expr, _ = names.topic(key, type_name, "MS")
        self._subscriber = names.session.declare_subscriber(key_expr, self._take)

    def _take(self, sample):
        try:
            message = self._store.deserialize_cdr(bytes(sample.payload.to_bytes()), self._type)
        except Exception:  # noqa: BLE001 (anything a foreign publisher sends)
            with self._lock:
                self.malformed += 1
            return
        with self._lock:
            self._newest = (message, time.monotonic())
            self.received += 1

    def newest(self):
        """(message, arrival time) or None."""
        with self._lock:
            return self._newest


def stamp(store, t_ns: int, frame_id: str):
    """A std_msgs/Header stamped `t_ns` (ns since the epoch, the robot's clock)."""
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame_id)


def status(store, node: str, level: int, code: str, message: str, values: dict):
    """A tidybot_msgs/Status with `values` as key/value strings."""
    Status = store.types["tidybot_msgs/msg/Status"]
    KeyValue = store.types["diagnostic_msgs/msg/KeyValue"]
    return Status(
        header=stamp(store, time.time_ns(), ""),
        level=level,
        node=node,
        code=code,
        message=message,
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
    )
