"""Writes a dataset with the real `lerobot` package (LeRobotDataset.create, images, two episodes in one data
file, the task as text), then prints as one JSON object what LeRobot itself reads back at a few frames: state,
action, and each camera image's mean (its float 0..1 CHW tensor), for the other side to compare.

usage: lerobot_writes.py OUT_DIR
"""
import json
import os
import sys

os.environ["HF_HUB_OFFLINE"] = "1"
import numpy as np  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

out = sys.argv[1]
image = {"dtype": "image", "shape": (84, 84, 3), "names": ["height", "width", "channels"]}
features = {
    "observation.state": {"dtype": "float32", "shape": (11,), "names": None},
    "action": {"dtype": "float32", "shape": (13,), "names": None},
    "observation.images.base": image,
    "observation.images.wrist": image,
}
written = LeRobotDataset.create("local/written", fps=10, root=out, features=features, use_videos=False)
rng = np.random.default_rng(0)
for length in (20, 24):
    for _ in range(length):
        written.add_frame(
            {
                "observation.state": rng.standard_normal(11).astype(np.float32),
                "action": rng.standard_normal(13).astype(np.float32),
                "observation.images.base": rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                "observation.images.wrist": rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                "task": "lift the cube",
            }
        )
    written.save_episode()
written.finalize()

read = LeRobotDataset("local/written", root=out)
frames = {}
for i in (0, 19, 20, 43):
    item = read[i]
    frames[str(i)] = {
        "episode_index": int(item["episode_index"]),
        "frame_index": int(item["frame_index"]),
        "state": item["observation.state"].tolist(),
        "action": item["action"].tolist(),
        "base_mean": float(item["observation.images.base"].double().mean()),
        "wrist_mean": float(item["observation.images.wrist"].double().mean()),
        "task": item["task"],
    }
print(json.dumps({"frames": len(read), "episodes": read.num_episodes, "read": frames}))
