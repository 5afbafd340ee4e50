"""Cost of the DINO point features (``lerobot_hemidiff.perception.dino``) on this CPU, and of recording with them.

Run from the repository root:

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.dino_features --repeats 10 --demos 2 [--threads 2]
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.dino_features --repeats 2 --demos 1 --results /tmp/dino_features

Two randomly initialised ``Dinov2Model``s (timing needs no trained weights): ViT-S/14-sized (dinov2-small's shape:
hidden 384, 12 layers, 6 heads, MLP 1536, patch 14) and the 2-layer, 32-wide model of the tests. On a rendered
LiftTray frame (3 cameras at 96x128, 512 points) each is timed ``--repeats`` times per DINO input size: the network
alone (the 3 cameras in one batch) and the whole feature step (network + lifting, sampling and fusion), both per
camera. Then ``hemidiff-demos`` records ``--demos`` LiftTray episodes with ``rgb pointcloud tactile dino`` (ViT-S)
and, for comparison, with the segmentation stand-in ``semantic``; the cost of 50 demonstrations is estimated from
their frames per episode x 3 cameras x the measured time per camera frame, and from the two recordings' difference.
Writes ``benchmarks/results/dino_features/`` (``results.json``, ``report.md``; commit and load average from
``benchmarks.provenance``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gym_bimanual  # noqa: F401
import gymnasium as gym
import numpy as np
import torch
from transformers import Dinov2Config, Dinov2Model

from benchmarks import provenance, schema
from lerobot_hemidiff.perception import dino
from lerobot_hemidiff.workflows import demos

SUITE = "dino_features"
MODELS = {
    "ViT-S/14": {"hidden_size": 384, "num_hidden_layers": 12, "num_attention_heads": 6, "intermediate_size": 1536},
    "tiny (tests)": {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 64},
}
INPUT_SIZES = {"ViT-S/14": [None, (224, 294)], "tiny (tests)": [None]}
"""None: the camera image rounded to the patch size (the default, 98x126 for 96x128 images)."""
DEMO_MODALITIES = ["rgb", "pointcloud", "tactile"]
TITLE = "DINO point features: cost per camera frame and of recording"


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=10, help="timed frames per model and input size")
    p.add_argument("--demos", type=int, default=2, help="episodes recorded with dino and with semantic")
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads (1: steady on a CPU other processes share; 2: all cores)"
    )
    schema.add_results_argument(p, SUITE)
    return p.parse_args(argv)


def save_model(name: str, root: Path) -> str:
    torch.manual_seed(0)
    path = root / name.split()[0].replace("/", "_")
    Dinov2Model(Dinov2Config(patch_size=14, image_size=224, **MODELS[name])).save_pretrained(path)
    return str(path)


def rendered_frame():
    env = gym.make("gym_bimanual/LiftTray-v0", modalities=dino.env_modalities(["pointcloud", "dino"]))
    obs, _ = env.reset(seed=0)
    geometry = env.unwrapped.camera_geometry()
    views = [dino.CameraView(obs["pixels"][c], obs["depth"][c], *geometry[c]) for c in env.unwrapped.cameras]
    xyz = obs["pointcloud"][:, :3]
    env.close()
    return xyz, views


def time_model(weights: str, input_size, xyz, views, repeats: int) -> dict:
    features = dino.DinoFeatures.load(weights, input_size=input_size)
    images = np.stack([v.rgb for v in views])
    features.point_features(xyz, views)  # warm-up
    network, whole = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        features.patch_grids(images)
        network.append(time.perf_counter() - start)
        start = time.perf_counter()
        features.point_features(xyz, views)
        whole.append(time.perf_counter() - start)
    per_camera = 1000 / len(views)
    return {
        "input_size": list(features.input_size_for(views[0].rgb.shape[:2])),
        "parameters": sum(p.numel() for p in features.model.parameters()),
        "network_ms_per_camera": round(float(np.median(network)) * per_camera, 2),
        "features_ms_per_camera": round(float(np.median(whole)) * per_camera, 2),
        "features_ms_per_camera_min": round(float(np.min(whole)) * per_camera, 2),
    }


def record(root: Path, modalities: list[str], episodes: int, weights: str | None) -> dict:
    summary = demos.run(demos.DemosConfig(task="LiftTray-v0", episodes=episodes, root=str(root),
                                          modalities=list(modalities), dino_weights=weights))
    info = json.loads((root / "meta" / "info.json").read_text())
    return {
        "modalities": modalities,
        "episodes": summary["episodes_in_dataset"],
        "frames": info["total_frames"],
        "seconds": summary["seconds"],
        **({"dino": summary["dino"]} if "dino" in summary else {}),
    }


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    run = provenance.start(SUITE, sys.argv[1:] if argv is None else argv)
    torch.set_num_threads(args.threads)
    xyz, views = rendered_frame()
    timings = []
    with tempfile.TemporaryDirectory(prefix="dino_bench_") as tmp:
        tmp = Path(tmp)
        weights = {name: save_model(name, tmp) for name in MODELS}
        for name, sizes in INPUT_SIZES.items():
            for size in sizes:
                row = {"model": name, **time_model(weights[name], size, xyz, views, args.repeats)}
                print(row, flush=True)
                timings.append(row)
        recording = {
            "dino": record(tmp / "dino", [*DEMO_MODALITIES, "dino"], args.demos, weights["ViT-S/14"]),
            "semantic": record(tmp / "semantic", [*DEMO_MODALITIES, "semantic"], args.demos, None),
        }
    vit = next(r for r in timings if r["model"] == "ViT-S/14" and r["input_size"] == [98, 126])
    rec, base = recording["dino"], recording["semantic"]
    frames_per_demo = rec["frames"] / rec["episodes"]
    ms = vit["features_ms_per_camera"]
    estimate = {
        "frames_per_demo": round(frames_per_demo, 1),
        "features_ms_per_camera": ms,
        "dino_seconds_from_timing": round(50 * frames_per_demo * 3 * ms / 1000, 1),
        "fit_seconds": round(dino.FIT_SEEDS * 3 * ms / 1000, 1),
        "extra_seconds_from_recording": round(50 * (rec["seconds"] - base["seconds"]) / rec["episodes"], 1),
    }
    prov = run.finish(torch_threads=torch.get_num_threads())
    settings = {"repeats": args.repeats, "threads": args.threads, "image_size": [96, 128], "cameras": 3,
                "points": 512}
    per_camera = schema.section(
        "per_camera",
        "Time per camera frame (randomly initialised weights, median of the repeats)",
        [
            schema.column("model"),
            schema.column("parameters", fmt="{parameters:,}"),
            schema.column("input_size", "DINO input", "{input_size[0]}x{input_size[1]}"),
            schema.column("network_ms_per_camera", "network ms / camera"),
            schema.column("features_ms_per_camera", "features ms / camera (min)",
                          "{features_ms_per_camera} ({features_ms_per_camera_min})"),
        ],
        timings,
        provenance=prov,
        settings=settings,
        description="A rendered LiftTray frame's 3 cameras in one batch, divided by 3. Features = network + "
        "projecting, sampling and fusing 512 points.",
        notes=["Other processes shared the CPU whenever the load average exceeds the 2 cores (see the load)."],
    )
    recording_section = schema.section(
        "recording",
        f"Recording {args.demos} LiftTray demos with hemidiff-demos, and 50 demos estimated",
        [
            schema.column("modalities", fmt="{modalities}"),
            schema.column("episodes"),
            schema.column("frames"),
            schema.column("seconds", "seconds (summary)"),
        ],
        [{**r, "modalities": " ".join(r["modalities"])} for r in (rec, base)],
        provenance=prov,
        settings={**settings, "dino_model": "ViT-S/14", "dino_input": "default (98x126)"},
        extra={"estimate_50_demos": estimate, "dino_report": rec["dino"]},
        notes=[
            (
                f"The summary's seconds leave out loading the model and fitting the projection ({dino.FIT_SEEDS} "
                f"frames); the recorder's own report, fitting included: {rec['dino']}."
            ),
            (
                f"50 demos: {estimate['frames_per_demo']} frames per demo x 3 cameras x {ms} ms = "
                f"{estimate['dino_seconds_from_timing']} s of DINO features (+ {estimate['fit_seconds']} s fitting); "
                f"from the two recordings' difference: {estimate['extra_seconds_from_recording']} s more than with "
                "`semantic` (+ the fit)."
            ),
        ],
    )
    res = schema.result(SUITE, TITLE, [per_camera, recording_section], description=__doc__.split("\n")[0])
    schema.write(res, args.results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
