"""Our networks against the engines users would pick instead, on one CP-1 step of identical weights and
inputs: PyTorch (CPU) and ONNX Runtime (the network exported from PyTorch), with the same thread count.

`policy bench-export` writes the step (checkpoint, inputs, our outputs and times) into a directory; this
script builds the same modules in PyTorch from the spec's module tree (the UNet of
policy/tests/fixtures/make_unet_fixture.py; ResNet-18 with GroupNorm from torchvision, as robomimic builds
it; SpatialSoftmax), loads the checkpoint by name, checks that PyTorch and ONNX Runtime agree with our
outputs (1e-4, relative to the output's scale), times both, and prints one table with ratios.
Run through scripts/bench_vs.sh, which makes the venv and the export.
"""

import argparse
import json
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
import torchvision
from safetensors.torch import load_file
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "policy" / "tests" / "fixtures"))
from make_unet_fixture import ConditionalUnet1D  # noqa: E402

TOLERANCE = 1e-4


class SpatialSoftmax(nn.Module):
    """1x1 conv to K maps, softmax over positions, expected (x, y) per map with linspace(-1, 1) grids."""

    def __init__(self, c_in, keypoints):
        super().__init__()
        self.nets = nn.Conv2d(c_in, keypoints, 1)
        self.keypoints = keypoints

    def forward(self, features):
        b, _, h, w = features.shape
        p = torch.softmax(self.nets(features).reshape(b, self.keypoints, h * w), dim=-1)
        gy, gx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        grid = torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)
        return (p @ grid).reshape(b, 2 * self.keypoints)


class ResNet18Trunk(nn.Module):
    """torchvision's ResNet-18 with GroupNorm(C/16), fc and avgpool removed: names `nets.0..7`."""

    def __init__(self):
        super().__init__()
        net = torchvision.models.resnet18(weights=None, norm_layer=lambda c: nn.GroupNorm(c // 16, c))
        self.nets = nn.Sequential(*list(net.children())[:-2])

    def forward(self, x):
        return self.nets(x)


class SmallCnnTrunk(nn.Module):
    """The `lite` trunk: 3x3 stride-2 convs, each with GroupNorm(max(C/16, 1)) and ReLU."""

    def __init__(self, channels):
        super().__init__()
        layers, c_in = [], 3
        for c in channels:
            layer = nn.Module()
            layer.conv = nn.Conv2d(c_in, c, 3, 2, 1)
            layer.norm = nn.GroupNorm(max(c // 16, 1), c)
            layers.append(layer)
            c_in = c
        self.layers = nn.ModuleList(layers)

    def forward(self, x):
        for layer in self.layers:
            x = torch.relu(layer.norm(layer.conv(x)))
        return x


class CameraEncoder(nn.Module):
    def __init__(self, encoder):
        super().__init__()
        k = encoder["num_keypoints"]
        if encoder["kind"] == "resnet18_spatial_softmax":
            self.backbone, channels = ResNet18Trunk(), 512
        elif encoder["kind"] == "small_cnn":
            self.backbone, channels = SmallCnnTrunk(encoder["channels"]), encoder["channels"][-1]
        else:
            raise SystemExit(f"no encoder of kind {encoder['kind']} to compare")
        self.pool = SpatialSoftmax(channels, k)
        self.linear = nn.Linear(2 * k, encoder["feature_dim"])

    def forward(self, images):
        return torch.relu(self.linear(self.pool(self.backbone(images))))


class Step(nn.Module):
    """One new frame of every camera encoded (centre crop), the window of n_obs_steps copies of that frame
    with the state, and one UNet call."""

    def __init__(self, exported):
        super().__init__()
        obs = exported["observation"]
        self.crop, self.n_obs = obs["crop_size"], exported["n_obs_steps"]
        self.obs_encoder = nn.ModuleDict({c: CameraEncoder(obs["encoder"]) for c in obs["cameras"]})
        u = exported["unet"]
        self.model = ConditionalUnet1D(u["input_dim"], u["obs_dim"], u["step_embed_dim"], u["down_dims"],
                                       u["kernel_size"], u["n_groups"], u["s_conditioning"])

    def centre(self, images):
        h, w = images.shape[-2:]
        top, left = math.floor((int(h) - self.crop) / 2 + 0.5), math.floor((int(w) - self.crop) / 2 + 0.5)
        return images[..., top:top + self.crop, left:left + self.crop]

    def encode(self, *images):
        return [enc(self.centre(img)) for enc, img in zip(self.obs_encoder.values(), images)]

    def forward(self, state, x, t, s, *images):
        features = self.encode(*images)
        frame = torch.cat(features + [state], dim=1)
        y = self.model(x, t, torch.cat([frame] * self.n_obs, dim=1), s)
        return (y, *features)


class Encode(nn.Module):
    """The step's encoder part alone (for its own ONNX model)."""

    def __init__(self, step):
        super().__init__()
        self.step = step

    def forward(self, *images):
        return tuple(self.step.encode(*images))


def onnx_session(module, inputs, input_names, args, path):
    """`module` exported to ONNX at `path` and opened in ONNX Runtime with the bench's threads; with the feed
    of `inputs` by name."""
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated (and warns about its tracing); it exports these fixed-shape
        # networks exactly, which the agreement check verifies.
        warnings.simplefilter("ignore")
        torch.onnx.export(module, inputs, str(path), input_names=input_names, opset_version=17, dynamo=False)
    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return session, {n: v.numpy() for n, v in zip(input_names, inputs)}


def timed(runs, f):
    for _ in range(3):
        f()
    ms = []
    for _ in range(runs):
        start = time.perf_counter()
        f()
        ms.append((time.perf_counter() - start) * 1e3)
    return statistics.median(ms)


def agreement(name, got, want):
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    scale = max(1.0, float(np.abs(want).max()))
    worst = float(np.abs(got - want).max()) / scale
    if worst > TOLERANCE:
        raise SystemExit(f"{name} differs from ours by {worst:.2e} (relative to {scale:.3g}): not the same network")
    return worst


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("export", type=Path, help="the directory `policy bench-export` wrote")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)

    exported = json.loads((args.export / "ours.json").read_text())
    io = load_file(str(args.export / "io.safetensors"))
    step = Step(exported).eval()
    weights = load_file(str(args.export / "ckpt" / "model.safetensors"))
    missing, unexpected = step.load_state_dict(weights, strict=False)
    if missing or unexpected:
        raise SystemExit(f"checkpoint names do not fit the PyTorch modules: missing {missing}, unexpected {unexpected}")
    cameras = len(exported["observation"]["cameras"])
    images = [io[f"input.image.{c}"] for c in range(cameras)]
    inputs = (io["input.state"], io["input.x"], io["input.t"], io["input.s"], *images)
    ours_out = [io["output.y"]] + [io[f"output.features.{c}"] for c in range(cameras)]
    names = ["y"] + [f"features.{c}" for c in range(cameras)]

    with torch.inference_mode():
        torch_out = step(*inputs)
        torch_diff = max(agreement(f"PyTorch {n}", t, o) for n, t, o in zip(names, torch_out, ours_out))
        features = step.encode(*images)
        frame = torch.cat(features + [io["input.state"]], dim=1)
        cond = torch.cat([frame] * step.n_obs, dim=1)
        torch_ms = {
            "encoder": timed(args.runs, lambda: step.encode(*images)),
            "unet": timed(args.runs, lambda: step.model(io["input.x"], io["input.t"], cond, io["input.s"])),
            "step": timed(args.runs, lambda: step(*inputs)),
        }

    # The whole step, and its two parts on their own, each exported and run as its own ONNX model.
    unet_inputs = (io["input.x"], io["input.t"], cond, io["input.s"])
    sessions = {
        "step": onnx_session(step, inputs, ["state", "x", "t", "s"] + [f"image_{c}" for c in range(cameras)],
                             args, args.export / "step.onnx"),
        "encoder": onnx_session(Encode(step), tuple(images), [f"image_{c}" for c in range(cameras)], args,
                                args.export / "encoder.onnx"),
        "unet": onnx_session(step.model, unet_inputs, ["x", "t", "cond", "s"], args, args.export / "unet.onnx"),
    }
    ort_out = sessions["step"][0].run(None, sessions["step"][1])
    ort_diff = max(agreement(f"ONNX Runtime {n}", o, w) for n, o, w in zip(names, ort_out, ours_out))
    ort_ms = {key: timed(args.runs, lambda s=s, f=f: s.run(None, f)) for key, (s, f) in sessions.items()}

    ours = {row["weights"]: row for row in exported["ours"]}
    best = min(ours.values(), key=lambda r: r["step"]["median_ms"])
    print(f"\nOne CP-1 step of the `{exported['preset']}` networks, batch 1, {args.threads} threads, "
          f"medians of {args.runs} (torch {torch.__version__}, onnxruntime {ort.__version__}); "
          f"PyTorch agrees with ours to {torch_diff:.1e}, ONNX Runtime to {ort_diff:.1e}\n")
    header = "| part | " + " | ".join(f"ours, {w} weights" for w in ours) + " | PyTorch | ONNX Runtime | PyTorch / ours | ONNX Runtime / ours |"
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    parts = [("encoder", "encoder: one new frame of each camera"), ("unet", "UNet call"), ("step", "CP-1 step (encoder + UNet)")]
    table = []
    for key, label in parts:
        ours_ms = [ours[w][key]["median_ms"] for w in ours]
        t_ms, o_ms = torch_ms.get(key), ort_ms.get(key)
        fmt = lambda v: "-" if v is None else f"{v:.2f}"
        mine = best[key]["median_ms"]
        ratio = lambda v: "-" if v is None else f"{v / mine:.2f}x"
        print(f"| {label} | " + " | ".join(f"{v:.2f}" for v in ours_ms)
              + f" | {fmt(t_ms)} | {fmt(o_ms)} | {ratio(t_ms)} | {ratio(o_ms)} |")
        table.append({"part": key, "ours_ms": dict(zip(ours, ours_ms)), "pytorch_ms": t_ms, "onnxruntime_ms": o_ms})
    print(f"\nRatios are against ours with {best['weights']} weights (the fastest of ours on the step); "
          "above 1x we are faster.")
    if args.json:
        args.json.write_text(json.dumps({"preset": exported["preset"], "threads": args.threads, "rows": table,
                                         "pytorch_agreement": torch_diff, "onnxruntime_agreement": ort_diff}))


if __name__ == "__main__":
    main()
