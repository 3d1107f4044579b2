"""Reads a dataset with the real `lerobot` package, offline, as a Diffusion Policy config asks for it, and
prints what it got as one JSON object: frame and episode counts, each feature's shape and dtype, every
distinct task text, each episode's length, and one window (state at -0.1 s and 0, 16 action rows) at the
frame asked for.

usage: lerobot_reads.py DATASET_DIR FRAME
"""
import json
import os
import sys

os.environ["HF_HUB_OFFLINE"] = "1"
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

root, frame = sys.argv[1], int(sys.argv[2])
plain = LeRobotDataset("local/tidybot", root=root)
item = plain[0]
features = {
    k: {"shape": list(v.shape), "dtype": str(v.dtype).removeprefix("torch.")}
    for k, v in item.items()
    if hasattr(v, "shape")
}
tasks = sorted({plain[i]["task"] for i in range(len(plain))})
lengths = {}
for i in range(len(plain)):
    e = int(plain.hf_dataset[i]["episode_index"])
    lengths[e] = lengths.get(e, 0) + 1
windows = LeRobotDataset(
    "local/tidybot",
    root=root,
    delta_timestamps={"observation.state": [-0.1, 0.0], "action": [0.1 * k for k in range(16)]},
)
w = windows[frame]
print(
    json.dumps(
        {
            "frames": len(plain),
            "episodes": plain.num_episodes,
            "features": features,
            "tasks": tasks,
            "task_type": type(item["task"]).__name__,
            "episode_lengths": [lengths[e] for e in sorted(lengths)],
            "window": {
                "state": w["observation.state"].tolist(),
                "action": w["action"].tolist(),
                "state_is_pad": w["observation.state_is_pad"].tolist(),
                "action_is_pad": w["action_is_pad"].tolist(),
            },
        }
    )
)
