"""hemidiff-compose: merge separately trained HemiDiff experts into one HemiDiff checkpoint.

    hemidiff-compose --expert rgb=runs/rgb/checkpoints/last/pretrained_model \
                     --expert tactile=runs/tactile/checkpoints/last/pretrained_model \
                     [--router-mode asymmetric|global|uniform|fixed] [--fixed-weights 0.7 0.3] --out composed/
    hemidiff-compose --share-stats ROOT_A ROOT_B ROOT_PAIRED   # one set of statistics, before training any expert

`--expert NAME=PATH` takes the expert named or of modality NAME from the checkpoint PATH (or its only expert) and
renames it NAME; what must agree and what is written: `lerobot_hemidiff.workflows.compose`.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from lerobot.datasets.utils import STATS_PATH

from lerobot_hemidiff.configuration_hemidiff import ROUTER_MODES
from lerobot_hemidiff.workflows.compose import compose, share_stats


def parse_expert(text: str) -> tuple[str, Path]:
    """'NAME=PATH' -> (NAME, PATH)."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise ValueError(f"--expert must be NAME=PATH, got {text!r}.")
    return name, Path(path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="hemidiff-compose", description=__doc__.split("\n\n")[0])
    task = parser.add_mutually_exclusive_group(required=True)
    task.add_argument("--expert", action="append", metavar="NAME=PATH",
                      help="an expert to compose: NAME=pretrained_model directory (repeat, at least twice)")
    task.add_argument("--share-stats", nargs="+", type=Path, metavar="DATASET_ROOT",
                      help="instead of composing: give these datasets one shared set of statistics (before training)")
    parser.add_argument("--router-mode", default="asymmetric", choices=ROUTER_MODES,
                        help="router of the composed policy (default: asymmetric, to be trained router-only)")
    parser.add_argument("--fixed-weights", type=float, nargs="+", default=[],
                        help="router_mode=fixed: N weights (both arms) or 2N (left arm's N, then right arm's N)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the router's initialisation")
    parser.add_argument("--reference-dataset", type=Path, default=None, metavar="DATASET_ROOT",
                        help="dataset giving the coordination reference (default: the first expert's); pass the "
                             "router's training dataset when training the router with lerobot-train")
    parser.add_argument("--out", type=Path, help="output checkpoint directory (with --expert)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    try:
        if args.share_stats:
            share_stats(args.share_stats)
            print("\n".join(str(root / STATS_PATH) for root in args.share_stats))
            return
        if args.out is None:
            raise ValueError("--out DIR is required to compose experts.")
        out = compose([parse_expert(e) for e in args.expert], args.out, args.router_mode, args.fixed_weights,
                      args.seed, args.reference_dataset)
    except ValueError as err:
        parser.exit(2, f"hemidiff-compose: error: {err}\n")
    print(out)


if __name__ == "__main__":
    main()
