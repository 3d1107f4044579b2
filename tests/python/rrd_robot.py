"""Reads the robot out of one of our .rrd recordings with rerun's own reader (rerun-sdk's catalog server and
dataframe API on loopback), and composes the link transforms the viewer would compose.

usage: rrd_robot.py RECORDING.rrd FROM_LINK TO_LINK STEP [STEP ...]

Prints one JSON object:
  links:  every link entity path under /world/robot (static or per step)
  urdf:   the robot description text the recording holds
  steps:  {step: {"joints": [7 values of /robot/joints/joint_k],
                  "pose": {"position": [...], "quaternion": [x, y, z, w]}}}
          where pose is TO_LINK in FROM_LINK, composed in float64 from the recorded (parent-from-child)
          transforms along the entity path; in_world is TO_LINK's position composed from the root, and
          world_tool the recording's /world/tool point at that step.
"""

import json
import sys

import numpy as np
import pyarrow as pa
import rerun as rr

ROOT = "/world/robot/"


def one(value):
    """A component cell as one vector: cells are lists of instances, a transform has one."""
    if value is None:
        return None
    while isinstance(value, list) and value and isinstance(value[0], list):
        assert len(value) == 1, value
        value = value[0]
    return value


def rotation(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix(translation, quaternion):
    m = np.eye(4)
    q = np.array(quaternion, dtype=np.float64)
    m[:3, :3] = rotation(q / np.linalg.norm(q))
    m[:3, 3] = np.array(translation, dtype=np.float64)
    return m


def quaternion(m):
    r = m[:3, :3]
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return [x, y, z, w]


def transforms(table: pa.Table):
    """{entity path: (translation column, quaternion column)} for every Transform3D in the table."""
    found = {}
    for name in table.column_names:
        if ":Transform3D:" not in name or not name.startswith(ROOT):
            continue
        entity, _, component = name.split(":", 2)
        found.setdefault(entity, {})[component] = table.column(name).to_pylist()
    return found


def main():
    path, from_link, to_link = sys.argv[1:4]
    steps = [int(s) for s in sys.argv[4:]]
    with rr.server.Server(host="127.0.0.1", datasets={"episode": [path]}) as server:
        dataset = server.client().get_dataset("episode")
        static = dataset.reader(index=None).to_arrow_table()
        temporal = dataset.reader(index="step").to_arrow_table()

    entities = set()
    for table in (static, temporal):
        for name in table.column_names:
            if name.startswith(ROOT):
                entities.add(name.split(":", 1)[0])
    links = sorted(e for e in entities if not e.endswith(("/body", "/fingers")))
    urdf = static.column("/robot/urdf:TextDocument:text").to_pylist()[0][0]

    fixed = {e: (one(c["translation"][0]), one(c["quaternion"][0])) for e, c in transforms(static).items()}
    moving = transforms(temporal)
    step_rows = temporal.column("step").to_pylist()

    chain_end = next(e for e in links if e.endswith("/" + to_link))
    parts = chain_end[len(ROOT):].split("/")
    paths = [ROOT + "/".join(parts[: i + 1]) for i in range(len(parts))]
    start = parts.index(from_link)
    tool_points = temporal.column("/world/tool:Points3D:positions").to_pylist()

    def link_matrix(entity, row):
        if entity in moving:
            return matrix(one(moving[entity]["translation"][row]), one(moving[entity]["quaternion"][row]))
        return matrix(*fixed[entity])

    out = {"links": links, "urdf": urdf, "steps": {}}
    for step in steps:
        row = step_rows.index(step)
        joints = []
        for k in range(1, 8):
            value = one(temporal.column(f"/robot/joints/joint_{k}:Scalars:scalars").to_pylist()[row])
            joints.append(value[0] if isinstance(value, list) else value)
        pose, world = np.eye(4), np.eye(4)
        for i, entity in enumerate(paths):
            m = link_matrix(entity, row)
            world = world @ m
            if i > start:
                pose = pose @ m
        out["steps"][str(step)] = {
            "joints": joints,
            "pose": {"position": pose[:3, 3].tolist(), "quaternion": quaternion(pose)},
            "in_world": world[:3, 3].tolist(),
            "world_tool": one(tool_points[row]),
        }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
