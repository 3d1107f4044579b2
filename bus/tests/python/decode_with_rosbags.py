"""Decode payloads that our Rust publisher produced with an independent CDR implementation (rosbags), using
nothing but the .msg files in bus/msg/, and compare every field with what the Rust side says it sent.

Also re-serialises each decoded message with rosbags and requires the bytes to be identical to ours.

usage: decode_with_rosbags.py --msg-dir bus/msg --cases DIR
DIR holds N.cdr (the raw Zenoh payload) and N.json ({"type": "pkg/msg/Name", "expected": {...}}) pairs.
Prints one JSON summary line; exits 1 on any mismatch.
"""

import argparse
import dataclasses
import json
import pathlib
import sys

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def load_typestore(msg_dir: pathlib.Path):
    store = get_typestore(Stores.EMPTY)  # no built-in definitions: only ours
    types = {}
    for path in sorted(msg_dir.rglob("*.msg")):
        rel = path.relative_to(msg_dir).with_suffix("")
        name = "/".join(rel.parts)  # pkg/msg/Name
        types.update(get_types_from_msg(path.read_text(), name))
    store.register(types)
    return store, sorted(types)


def mismatches(got, want, path="msg"):
    """Yields a description of every difference between a rosbags value and the expected JSON value."""
    if dataclasses.is_dataclass(got):
        # rosbags lists .msg constants (upper case by ROS rules) beside the fields; they are not on the wire.
        fields = [f.name for f in dataclasses.fields(got)
                  if not f.name.startswith("__") and not f.name.isupper()]
        if not isinstance(want, dict) or sorted(fields) != sorted(want):
            yield f"{path}: fields {fields} vs {sorted(want) if isinstance(want, dict) else want!r}"
            return
        for f in fields:
            yield from mismatches(getattr(got, f), want[f], f"{path}.{f}")
    elif isinstance(got, np.ndarray):
        expected = np.array(want, dtype=got.dtype)
        if got.shape != expected.shape or not np.array_equal(got, expected):
            yield f"{path}: {got.tolist()[:8]}... vs {want[:8]}..."
    elif isinstance(got, list):
        if len(got) != len(want):
            yield f"{path}: {len(got)} items vs {len(want)}"
            return
        for i, (g, w) in enumerate(zip(got, want)):
            yield from mismatches(g, w, f"{path}[{i}]")
    elif got != want:
        yield f"{path}: {got!r} vs {want!r}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--msg-dir", type=pathlib.Path, required=True)
    ap.add_argument("--cases", type=pathlib.Path, required=True)
    args = ap.parse_args()

    store, registered = load_typestore(args.msg_dir)
    errors, decoded, identical, types = [], 0, 0, set()
    for case in sorted(args.cases.glob("*.json")):
        spec = json.loads(case.read_text())
        raw = case.with_suffix(".cdr").read_bytes()
        msg = store.deserialize_cdr(raw, spec["type"])
        decoded += 1
        types.add(spec["type"])
        errors += [f"{case.name} {spec['type']}: {m}" for m in mismatches(msg, spec["expected"])]
        again = bytes(store.serialize_cdr(msg, spec["type"]))
        if again == raw:
            identical += 1
        else:
            errors.append(f"{case.name} {spec['type']}: rosbags re-serialises to different bytes "
                          f"({len(again)} vs {len(raw)})")
    print(json.dumps({"decoded": decoded, "byte_identical": identical, "types": sorted(types),
                      "registered": len(registered), "errors": errors}))
    sys.exit(1 if errors or decoded == 0 else 0)


if __name__ == "__main__":
    main()
