"""Read a bag that `replay bag` wrote with Foxglove's `mcap` package, decode every message with rosbags (from
our .msg files alone, and again from the ros2msg schema stored in the bag), and compare the messages the Rust
test lists with the values it decoded itself.

usage: read_mcap_bag.py BAG --msg-dir bus/msg --cases CASES.json
CASES.json: [{"topic": ..., "sequence": N, "type": "pkg/msg/Name", "expected": {...}}, ...]
Prints one JSON summary line; exits 1 on any mismatch.
"""

import argparse
import json
import pathlib
import sys

from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bus" / "tests" / "python"))
from decode_with_rosbags import load_typestore, mismatches  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bag", type=pathlib.Path)
    ap.add_argument("--msg-dir", type=pathlib.Path, required=True)
    ap.add_argument("--cases", type=pathlib.Path, required=True)
    args = ap.parse_args()
    ours, _ = load_typestore(args.msg_dir)
    from_schema = get_typestore(Stores.EMPTY)
    registered = set()
    cases = {(c["topic"], c["sequence"]): c for c in json.loads(args.cases.read_text())}
    counts, checked, problems = {}, 0, []
    with args.bag.open("rb") as f:
        reader = make_reader(f)
        profile = reader.get_header().profile
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
                problems.append(f"{channel.topic}: encodings {channel.message_encoding}/{schema.encoding}")
                continue
            if schema.name not in registered:
                from_schema.register(get_types_from_msg(schema.data.decode(), schema.name))
                registered.add(schema.name)
            decoded = ours.deserialize_cdr(message.data, schema.name)
            again = from_schema.deserialize_cdr(message.data, schema.name)
            if ours.serialize_cdr(decoded, schema.name) != message.data:
                problems.append(f"{channel.topic}#{message.sequence}: rosbags re-encodes other bytes")
            if from_schema.serialize_cdr(again, schema.name) != message.data:
                problems.append(f"{channel.topic}#{message.sequence}: the stored schema decodes otherwise")
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            case = cases.get((channel.topic, message.sequence))
            if case is not None:
                if case["type"] != schema.name:
                    problems.append(f"{channel.topic}: type {schema.name}, not {case['type']}")
                problems.extend(f"{channel.topic}#{message.sequence}: {m}"
                                for m in mismatches(decoded, case["expected"]))
                checked += 1
    print(json.dumps({"profile": profile, "topics": counts, "checked": checked, "problems": problems[:20]}))
    sys.exit(1 if problems or checked != len(cases) else 0)


if __name__ == "__main__":
    main()
