"""hemidiff-aloha-demos: record scripted demonstrations of a gym-aloha task as a local video LeRobot dataset.

    hemidiff-aloha-demos --task AlohaTransferCube-v0 --num-episodes 50 --root data/aloha_cube \\
        --repo-id local/aloha_sim_transfer_cube_scripted [--seed 0] [--image-size 480 640] [--keep-failures]

Seeds, layout and appending: `lerobot_hemidiff.workflows.aloha_demos`. A bad option value exits with status 2 and
one line naming it.
"""

from __future__ import annotations

import argparse
import json
import sys

from lerobot_hemidiff.aloha.tasks import TASKS
from lerobot_hemidiff.workflows.aloha_demos import AlohaDemosConfig, RootError, run

PROG = "hemidiff-aloha-demos"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, help=f"gym-aloha task: {', '.join(TASKS)}")
    p.add_argument("--num-episodes", type=int, required=True, help="episodes the dataset should hold at the end")
    p.add_argument("--root", required=True, help="dataset directory (created, or appended to)")
    p.add_argument("--repo-id", required=True, help="dataset repo id stored in the metadata (nothing is pushed)")
    p.add_argument("--seed", type=int, default=AlohaDemosConfig.seed, help="seed of the first attempt")
    p.add_argument("--image-size", nargs=2, type=int, default=list(AlohaDemosConfig.image_size), metavar=("H", "W"),
                   help="recorded top-camera size, rendered at that size (default: gym-aloha's 480 640)")
    p.add_argument("--keep-failures", action="store_true", help="also save episodes where the expert failed")
    p.add_argument("--max-steps", type=int, default=AlohaDemosConfig.max_steps,
                   help="steps per episode at most (default: LeRobot's ALOHA episode length)")
    p.add_argument("--max-attempts", type=int, default=None,
                   help="give up after this many new attempts (default: 3 x --num-episodes)")
    return p


def fail(err: Exception) -> int:
    """Report a bad option value or a root that does not fit in one line; the exit status."""
    print(f"{PROG}: {err}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``hemidiff-aloha-demos``."""
    args = parser().parse_args(argv)
    try:
        config = AlohaDemosConfig(**vars(args))
    except ValueError as err:
        return fail(err)
    try:
        summary = run(config)
    except RootError as err:
        return fail(err)
    print(json.dumps(summary))
    if summary["episodes_in_dataset"] < config.num_episodes:
        print(f"{PROG}: only {summary['episodes_in_dataset']} of {config.num_episodes} episodes after "
              f"{summary['attempts_this_run']} attempts (raise --max-attempts or use --keep-failures)")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
