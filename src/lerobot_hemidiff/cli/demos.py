"""hemidiff-demos: record scripted-expert demonstrations of a gym_bimanual task as a local LeRobot dataset.

    hemidiff-demos --task LiftTray-v0 --episodes 50 --root data/lift_tray \\
        [--modalities rgb pointcloud tactile semantic] [--cameras top left_wrist right_wrist] \\
        [--difficulty easy|medium|hard|'{"field": value}'] [--keep-failures] [--seed 0]

Seeds, appending, crash safety and DINO features: `lerobot_hemidiff.workflows.demos`. ``--modalities`` with no values
records the robot state only.
"""

from __future__ import annotations

import argparse
import json

from lerobot_hemidiff.workflows.demos import DemosConfig, UnknownTaskError, run


def parse_args(argv: list[str] | None = None) -> DemosConfig:
    p = argparse.ArgumentParser(prog="hemidiff-demos", description=__doc__.split("\n")[0])
    p.add_argument(
        "--task",
        required=True,
        help="task id, e.g. LiftTray-v0 (the gym_bimanual/ prefix is optional)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        required=True,
        help="episodes the dataset should hold at the end",
    )
    p.add_argument("--root", required=True, help="dataset directory (created, or appended to)")
    p.add_argument(
        "--repo-id",
        default=None,
        help="dataset repo id stored in the metadata (default local/<task>)",
    )
    p.add_argument(
        "--modalities", nargs="*", default=None, help="sensor modalities to record (default: every one the env has)"
    )
    p.add_argument("--cameras", nargs="+", default=list(DemosConfig.cameras))
    p.add_argument("--image-size", nargs=2, type=int, default=list(DemosConfig.image_size), metavar=("H", "W"))
    p.add_argument("--num-points", type=int, default=DemosConfig.num_points)
    p.add_argument(
        "--workspace-box",
        nargs=6,
        type=float,
        default=None,
        metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
        help="point-cloud crop box in metres (default: the environment's, which keeps the table top)",
    )
    p.add_argument("--fps", type=float, default=DemosConfig.fps, help="control rate (Hz)")
    p.add_argument(
        "--environment-state",
        action="store_true",
        help="also record observation.environment_state, a copy of the robot state (the input LeRobot's diffusion "
        "needs to train on the state alone)",
    )
    p.add_argument(
        "--difficulty",
        default=DemosConfig.difficulty,
        help="easy, medium, hard, or a JSON dict of difficulty fields",
    )
    p.add_argument(
        "--keep-failures",
        action="store_true",
        help="also save episodes where the expert failed",
    )
    p.add_argument(
        "--dino-weights",
        default=None,
        help="with --modalities ... dino: DINOv2 weights, a local directory or hub id (default: those of the root's "
        "projection)",
    )
    p.add_argument("--dino-channels", type=int, default=DemosConfig.dino_channels,
                   help="PCA channels per point kept from the DINO features")
    p.add_argument(
        "--dino-allow-download", action="store_true", help="let a hub id download (default: local cache only)"
    )
    p.add_argument("--seed", type=int, default=DemosConfig.seed, help="seed of the first attempt")
    p.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="give up after this many new attempts (3x)",
    )
    try:
        return DemosConfig(**vars(p.parse_args(argv)))
    except ValueError as err:
        p.error(str(err))


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``hemidiff-demos``."""
    config = parse_args(argv)
    try:
        summary = run(config)
    except UnknownTaskError as err:
        raise SystemExit(f"hemidiff-demos: {err}") from None
    print(json.dumps(summary))
    if summary["episodes_in_dataset"] < config.episodes:
        print(
            f"hemidiff-demos: only {summary['episodes_in_dataset']} of {config.episodes} episodes after "
            f"{summary['attempts_this_run']} attempts (raise --max-attempts or use --keep-failures)"
        )
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
