"""What each expert-parity variant costs on this CPU: one training step and one action chunk of its trained policy.

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.expert_cost
    MUJOCO_GL=egl .venv/bin/python -m benchmarks.expert_cost --variants diffusion pointcloud_xyz_128 --repeats 2 \
        --results /tmp/cost

Reads each variant's checkpoint (of its first training seed that has one) and demos from the parity workdir
(`benchmarks.reproduce.parity` trains them; a variant without one is skipped and named). Every policy is loaded
first, then timed interleaved (A B C A B C ...) in this process with its torch threads; the medians are reported
beside the fp32 matmul rate measured in the same run:

- `train_step_ms`: forward + backward + AdamW step (+ `update`, the EMA, where the policy has one) on one batch of the
  protocol's size from the variant's own demos, as lerobot-train runs it;
- `chunk_ms`: `select_action` right after `reset` on one demo frame, i.e. one whole chunk sampled with the
  checkpoint's schedule (the protocol's DDIM-10), the cost an evaluation pays every `n_action_steps` steps.

Writes the section `variants` of `benchmarks/results/expert_cost/` (`results.json`, `report.md`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from benchmarks import schema
from benchmarks.reproduce import cells, parity
from benchmarks.reproduce.__main__ import load_protocol
from benchmarks.training_speed import matmul_gflops
from lerobot_hemidiff.modalities import DEFAULT_MODALITY_KEYS

SUITE = "expert_cost"
TITLE = "What each expert-parity variant costs: a training step and an action chunk"
DESCRIPTION = ("The trained policy of each `benchmarks.reproduce.parity` variant, timed in one process: a "
               "training step at the protocol's batch and one sampled chunk (`python -m benchmarks.expert_cost`).")
COLUMNS = [
    schema.column("variant"),
    schema.column("points", "cloud points read"),
    schema.column("cameras"),
    schema.column("params_m", "parameters (M)", "{params_m:.1f}"),
    schema.column("train_step_ms", "training step, ms", "{train_step_ms:.0f}"),
    schema.column("chunk_ms", "action chunk, ms", "{chunk_ms:.0f}"),
]
SEEDS = (0, 1, 2)
"""Training seeds whose checkpoint may be timed, the first one found (the cost does not depend on the seed)."""
DEFAULT_VARIANTS = ("diffusion", "hemidiff_rgb", "pointcloud_xyz_128", "pointcloud_dp3",
                    "pointcloud_env_crop_512_96x128", "pointcloud_env_crop_512_wrists", "diffusion_wrists")


class Timed:
    """One variant's trained policy, a training batch and one observation frame, ready to time."""

    def __init__(self, checkpoint: Path, data: Path, batch_size: int):
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        from lerobot.policies.factory import make_policy, make_pre_post_processors

        config = PreTrainedConfig.from_pretrained(checkpoint)
        config.pretrained_path, config.device = checkpoint, "cpu"
        meta = LeRobotDataset(f"local/{data.name}", root=data).meta
        self.policy = make_policy(config, ds_meta=meta)
        self.preprocess, _ = make_pre_post_processors(config, pretrained_path=checkpoint)
        fps = meta.fps
        delta = {k: [i / fps for i in config.observation_delta_indices] for k in config.input_features}
        delta["action"] = [i / fps for i in config.action_delta_indices]
        windows = LeRobotDataset(f"local/{data.name}", root=data, delta_timestamps=delta)
        loader = torch.utils.data.DataLoader(windows, batch_size=batch_size, shuffle=True,
                                             generator=torch.Generator().manual_seed(0))
        self.batch = self.preprocess(next(iter(loader)))
        frame = LeRobotDataset(f"local/{data.name}", root=data)[len(windows) // 2]
        self.frame = self.preprocess({k: v.unsqueeze(0) if torch.is_tensor(v) else v for k, v in frame.items()})
        self.optimizer = torch.optim.AdamW(self.policy.get_optim_params(), lr=1e-4)
        self.params_m = sum(p.numel() for p in self.policy.parameters()) / 1e6
        cloud = config.input_features.get(DEFAULT_MODALITY_KEYS["pointcloud"])
        self.points = cloud.shape[0] if cloud else None
        """Points per cloud the policy reads (None: it reads none)."""

    def train_step(self) -> float:
        self.policy.train()
        start = time.perf_counter()
        loss, _ = self.policy.forward(self.batch)
        loss.backward()
        self.optimizer.step()
        self.optimizer.zero_grad()
        if hasattr(self.policy, "update"):
            self.policy.update()
        return time.perf_counter() - start

    def chunk(self) -> float:
        import torch

        self.policy.eval()
        self.policy.reset()
        start = time.perf_counter()
        with torch.no_grad():
            self.policy.select_action(dict(self.frame))
        return time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="cpu")
    parser.add_argument("--variants", nargs="+", choices=list(parity.VARIANTS), default=list(DEFAULT_VARIANTS))
    parser.add_argument("--repeats", type=int, default=10, help="timed rounds (after one warm-up round)")
    parser.add_argument("--workdir", type=Path, help="the parity workdir (default runs/reproduce/<protocol>)")
    args, run = schema.start(parser, SUITE, argv)
    import torch

    protocol, name = load_protocol(args.protocol)
    work = args.workdir or cells.ROOT / "runs" / "reproduce" / name
    task, s = parity.setting(protocol, cells.ROOT / "benchmarks" / "results" / "reproduce" / name)
    batch_size = json.loads(cells.config_path(protocol, "hemidiff").read_text())["batch_size"]
    timed, skipped = {}, []
    for variant in args.variants:
        changes = parity.VARIANTS[variant].sensors
        sensors = parity.with_sensors(protocol, changes)["sensors"]
        data = cells.demos_dir(work, task, s["difficulty"], parity.dataset_name(task, s, changes))
        found = [c for seed in SEEDS for c in [cells.final_checkpoint(parity.cell_dir(work, variant, seed, task, s),
                                                                      s["steps"])]
                 if (c / "model.safetensors").exists()]
        if not found:
            skipped.append(variant)
            continue
        timed[variant] = (Timed(found[0], data, batch_size), sensors)
    gflops_before = matmul_gflops()
    times = {v: {"train": [], "chunk": []} for v in timed}
    for round_ in range(args.repeats + 1):
        for variant, (t, _) in timed.items():
            train, chunk = t.train_step(), t.chunk()
            if round_:  # the first round warms up
                times[variant]["train"].append(train)
                times[variant]["chunk"].append(chunk)
    gflops_after = matmul_gflops()
    rows = [{"variant": variant, "points": t.points, "cameras": "+".join(sensors["cameras"]),
             "params_m": t.params_m, "train_step_ms": 1e3 * statistics.median(times[variant]["train"]),
             "chunk_ms": 1e3 * statistics.median(times[variant]["chunk"])}
            for variant, (t, sensors) in timed.items()]
    settings = {"protocol": name, "task": task, "setting": s, "batch_size": batch_size, "repeats": args.repeats,
                "threads": torch.get_num_threads(), "checkpoints": "each variant's first training seed with one"}
    notes = [f"fp32 matmul rate: {gflops_before:.0f} GFLOP/s before, {gflops_after:.0f} after (1024x1024, the same "
             "threads)."] + ([f"Skipped, no checkpoint: {', '.join(skipped)}."] if skipped else [])
    section = schema.section(
        "variants", "Training step and action chunk per variant", COLUMNS, rows, provenance=run.finish(),
        settings=settings, notes=notes, extra={"matmul_gflops": [gflops_before, gflops_after]},
        description="Medians over the timed rounds; every policy loaded first and timed interleaved.")
    schema.merge(args.results, SUITE, TITLE, section, description=DESCRIPTION)


if __name__ == "__main__":
    main()
