"""Writes a dataset with the real `lerobot` package (LeRobotDataset.create, two episodes in one data file, the
task as text), its cameras as images or as video (AV1, LeRobot's default, or H.264), then prints as one JSON
object what LeRobot itself reads back at a few frames: state, action, and each camera image's mean (its float
0..1 CHW tensor). Each of those images, as LeRobot decoded it, also goes to FRAMES_DIR as raw 8-bit HWC RGB
(`<index>_<camera>.rgb`), for the other side to compare pixel by pixel.

usage: lerobot_writes.py OUT_DIR STORAGE FRAMES_DIR     (STORAGE: image, av1 or h264)
"""
import json
import os
import sys
from pathlib import Path

os.environ["HF_HUB_OFFLINE"] = "1"
import numpy as np  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

out, storage, frames_dir = sys.argv[1], sys.argv[2], Path(sys.argv[3])
video = storage != "image"
camera = {"dtype": "video" if video else "image", "shape": (84, 84, 3), "names": ["height", "width", "channels"]}
features = {
    "observation.state": {"dtype": "float32", "shape": (11,), "names": None},
    "action": {"dtype": "float32", "shape": (13,), "names": None},
    "observation.images.base": camera,
    "observation.images.wrist": camera,
}
options = {"vcodec": "libsvtav1" if storage == "av1" else "h264"} if video else {}
written = LeRobotDataset.create("local/written", fps=10, root=out, features=features, use_videos=video, **options)
rng = np.random.default_rng(0)
yy, xx = np.mgrid[0:84, 0:84]


def picture(k, episode):
    """Noise for PNG (lossless, every pixel must match); for a codec, what cameras see: smooth shapes moving."""
    if not video:
        return rng.integers(0, 256, (84, 84, 3), dtype=np.uint8)
    cx, cy = 20 + 2 * k, 30 + 20 * episode
    disc = ((xx - cx) ** 2 + (yy - cy) ** 2 < 100) * 120
    return np.stack([(xx * 2 + k * 3) % 256, yy * 2 + disc, np.full_like(xx, 60 + 50 * episode)], -1).clip(0, 255).astype(
        np.uint8
    )


for episode, length in enumerate((20, 24)):
    for k in range(length):
        written.add_frame(
            {
                "observation.state": rng.standard_normal(11).astype(np.float32),
                "action": rng.standard_normal(13).astype(np.float32),
                "observation.images.base": picture(k, episode),
                "observation.images.wrist": 255 - picture(k, episode),
                "task": "lift the cube",
            }
        )
    written.save_episode()
written.finalize()

read = LeRobotDataset("local/written", root=out)
frames_dir.mkdir(parents=True, exist_ok=True)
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
    for name in ("base", "wrist"):
        chw = item[f"observation.images.{name}"].numpy()
        hwc = np.round(chw.transpose(1, 2, 0) * 255).clip(0, 255).astype(np.uint8)
        (frames_dir / f"{i}_{name}.rgb").write_bytes(hwc.tobytes())
print(json.dumps({"frames": len(read), "episodes": read.num_episodes, "read": frames}))
