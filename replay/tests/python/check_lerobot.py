"""Independent check of a dataset against the LeRobot v3 layout, with pyarrow only.

Usage: check_lerobot.py DATASET
       check_lerobot.py --stdin   (one dataset path a line; after each, its JSON line and then END)
Prints one JSON line with what it found; exits non-zero with the reason on the first violation.
"""
import io
import json
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.compute  # noqa: F401  (pa.compute)
import pyarrow.parquet as pq


def fail(reason):
    print(json.dumps({"ok": False, "reason": reason}))
    sys.exit(1)


def main(root):
    root = Path(root)
    info = json.loads((root / "meta/info.json").read_text())
    for key in ["codebase_version", "fps", "total_episodes", "total_frames", "total_tasks", "features",
                "data_path", "chunks_size", "splits"]:
        if key not in info:
            fail(f"info.json lacks {key}")
    if info["codebase_version"] != "v3.0":
        fail("codebase_version is not v3.0")
    features = info["features"]
    expected = {
        "observation.state": ("float32", [11]),
        "action": ("float32", [13]),
        "observation.images.base": (("image", "video"), None),
        "observation.images.wrist": (("image", "video"), None),
        "timestamp": ("float32", [1]),
        "frame_index": ("int64", [1]),
        "episode_index": ("int64", [1]),
        "index": ("int64", [1]),
        "task_index": ("int64", [1]),
    }
    for name, (dtype, shape) in expected.items():
        f = features.get(name)
        dtypes = dtype if isinstance(dtype, tuple) else (dtype,)
        if f is None or f["dtype"] not in dtypes or (shape is not None and f["shape"] != shape):
            fail(f"feature {name}: {f}")
    for name, n in [("observation.state", 11), ("action", 13)]:
        names = features[name].get("names")  # LeRobot's writer leaves them null when not given
        if names is not None and len(names) != n:
            fail(f"{name} names: {names}")
    height, width, channels = features["observation.images.base"]["shape"]
    cameras = ["observation.images.base", "observation.images.wrist"]
    # Cameras stored as video (LeRobot's default) are not in the data files but in mp4s of their own.
    in_table = [c for c in cameras if features[c]["dtype"] == "image"]
    in_video = [c for c in cameras if features[c]["dtype"] == "video"]
    if in_video and "video_path" not in info:
        fail("video features but no video_path")

    # LeRobot reads the task text from the pandas index of tasks.parquet (tasks.iloc[task_index].name).
    tasks = pq.read_table(root / "meta/tasks.parquet")
    pandas = tasks.schema.pandas_metadata or {}
    index = (pandas.get("index_columns") or [None])[0]
    if "task_index" not in tasks.column_names or not isinstance(index, str) or index not in tasks.column_names:
        fail(f"tasks.parquet: no task text as the pandas index ({tasks.schema})")
    if not pa.types.is_string(tasks.schema.field(index).type) and not pa.types.is_large_string(
        tasks.schema.field(index).type
    ):
        fail(f"tasks.parquet: the index {index} is not text")
    if tasks.num_rows != info["total_tasks"]:
        fail(f"tasks.parquet: {tasks.num_rows} rows, info.json says {info['total_tasks']}")

    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    if len(episodes) != info["total_episodes"]:
        fail(f"{len(episodes)} episode rows, info.json says {info['total_episodes']}")
    frames = 0
    for i, ep in enumerate(episodes):
        if ep["episode_index"] != i or ep["dataset_from_index"] != frames:
            fail(f"episode {i} index range {ep}")
        if ep["dataset_to_index"] - ep["dataset_from_index"] != ep["length"]:
            fail(f"episode {i} length {ep}")
        path = root / info["data_path"].format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
        data = pq.read_table(path)
        schema = data.schema
        # A file may hold several episodes (LeRobot's writer fills one up): this episode's rows.
        data = data.filter(pa.compute.equal(data["episode_index"], i))
        for name in ["observation.state", "action"]:
            t = schema.field(name).type
            if not (pa.types.is_fixed_size_list(t) or pa.types.is_list(t)) or t.value_type != pa.float32():
                fail(f"{path}: {name} is {t}")
        for name in in_video:
            prefix = f"videos/{name}/"
            if any(prefix + k not in ep for k in ["chunk_index", "file_index", "from_timestamp", "to_timestamp"]):
                fail(f"episode {i}: no video columns for {name}")
            if not ep[prefix + "to_timestamp"] > ep[prefix + "from_timestamp"] >= 0:
                fail(f"episode {i}: {name} from {ep[prefix + 'from_timestamp']} to {ep[prefix + 'to_timestamp']}")
            video = root / info["video_path"].format(
                video_key=name, chunk_index=ep[prefix + "chunk_index"], file_index=ep[prefix + "file_index"]
            )
            # An ISO base media file opens with an `ftyp` box.
            if not video.is_file() or video.read_bytes()[4:8] != b"ftyp":
                fail(f"episode {i}: {video} is not an mp4 file")
        for name in in_table:
            t = schema.field(name).type
            if not pa.types.is_struct(t) or t.field("bytes").type != pa.binary():
                fail(f"{path}: {name} is {t}")
        rows = data.to_pydict()
        n = data.num_rows
        if n != ep["length"]:
            fail(f"{path}: {n} rows for an episode of {ep['length']}")
        if rows["episode_index"] != [i] * n or rows["frame_index"] != list(range(n)):
            fail(f"{path}: episode/frame indices")
        if rows["index"] != list(range(frames, frames + n)):
            fail(f"{path}: global index")
        if any(len(s) != 11 for s in rows["observation.state"]) or any(len(a) != 13 for a in rows["action"]):
            fail(f"{path}: vector lengths")
        for name in in_table:
            png = rows[name][0]["bytes"]
            if png[:8] != b"\x89PNG\r\n\x1a\n":
                fail(f"{path}: image bytes are not PNG")
            # PNG IHDR: width and height as big-endian u32 at bytes 16..24.
            w, h = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
            if (w, h) != (width, height):
                fail(f"{path}: PNG is {w}x{h}, info.json says {width}x{height}")
        frames += n
    if frames != info["total_frames"]:
        fail(f"{frames} frames in the data, info.json says {info['total_frames']}")
    stats = json.loads((root / "meta/stats.json").read_text())
    for name in ["observation.state", "action"]:
        for key in ["min", "max", "mean", "std", "count"]:
            if key not in stats.get(name, {}):
                fail(f"stats.json: {name}.{key} missing")
        if len(stats[name]["mean"]) != expected[name][1][0]:
            fail(f"stats.json: {name} mean length")
    if stats["observation.state"]["count"] != [info["total_frames"]]:
        fail(f"stats.json counts {stats['observation.state']['count']} frames, info.json {info['total_frames']}")
    if len(stats["observation.images.base"]["mean"]) != 3:
        fail("stats.json: image stats are not per channel")
    print(json.dumps({"ok": True, "episodes": len(episodes), "frames": frames, "tasks": tasks.num_rows}))


def each_from_stdin():
    for line in sys.stdin:
        try:
            main(line.rstrip("\n"))
        except SystemExit:
            pass
        except Exception as e:  # a file that does not parse is a failed check, not the end of the checker
            print(json.dumps({"ok": False, "reason": f"{type(e).__name__}: {e}"}))
        print("END", flush=True)


if __name__ == "__main__":
    if sys.argv[1] == "--stdin":
        each_from_stdin()
    else:
        main(sys.argv[1])
