"""Deletes episodes from one of our datasets with the real `lerobot` package's dataset tools
(`delete_episodes`, as `lerobot-edit-dataset` runs it), which make the new stats.json from the kept episodes'
statistics in meta/episodes; prints that stats.json and the new dataset's size as one JSON object.

usage: lerobot_deletes.py DATASET OUT_DIR EPISODE [EPISODE ...]
"""
import json
import os
import sys

os.environ["HF_HUB_OFFLINE"] = "1"
from lerobot.datasets.dataset_tools import delete_episodes  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

root, out = sys.argv[1], sys.argv[2]
dropped = [int(e) for e in sys.argv[3:]]
ours = LeRobotDataset("local/ours", root=root)
kept = delete_episodes(ours, episode_indices=dropped, output_dir=out, repo_id="local/kept")
with open(os.path.join(out, "meta/stats.json")) as f:
    stats = json.load(f)
print(json.dumps({"episodes": kept.num_episodes, "frames": len(kept), "stats": stats}))
