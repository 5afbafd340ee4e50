"""`hemidiff-quickstart`: the project's main job, end to end on a CPU (`lerobot_hemidiff.workflows.main_job`).

Scripted demos -> `lerobot-train` -> `lerobot-eval`, nominal and with a corrupted camera -> the router weights over
one more episode of each, from the config files train.json and eval.json (`--config-dir`, default: the packaged
ones); each option below overrides one field of them for every stage. Every stage is resumable; the evaluations are
rerun only with `--force-eval`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lerobot_hemidiff.configuration_hemidiff import NOISE_SCHEDULERS, PREDICTION_TYPES
from lerobot_hemidiff.workflows import main_job
from lerobot_hemidiff.workflows.main_job import MainJobOptions


def parse_args(argv: list[str] | None = None) -> MainJobOptions:
    parser = argparse.ArgumentParser(prog="hemidiff-quickstart", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config-dir", type=Path, default=MainJobOptions.config_dir, help="folder with train.json "
                        f"(lerobot-train) and eval.json (lerobot-eval) (default: {MainJobOptions.config_dir})")
    parser.add_argument("--task", help="gym_bimanual task id (without the namespace)")
    parser.add_argument("--difficulty", help="task difficulty: a preset (easy, medium, hard) or a JSON dict of the "
                        "task's difficulty fields, the rest from easy")
    parser.add_argument("--episodes", type=int, default=MainJobOptions.episodes,
                        help="successful scripted demonstrations to record")
    parser.add_argument("--modalities", nargs="+", help="sensor modalities recorded and used by the experts besides "
                        "the state (rgb, pointcloud, semantic, tactile; `state` alone: a state expert)")
    parser.add_argument("--num-points", type=int, help="points per point cloud")
    parser.add_argument("--workspace-box", nargs=6, type=float, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                        help="point-cloud crop box (m)")
    parser.add_argument("--steps", type=int, help="training steps")
    parser.add_argument("--batch-size", type=int, help="training batch size")
    parser.add_argument("--down-dims", help="U-Net channels per stage, e.g. [64,128,256]")
    parser.add_argument("--prediction-type", choices=PREDICTION_TYPES, help="what the experts' U-Nets predict: the "
                        "noise (epsilon) or the clean action chunk (sample)")
    parser.add_argument("--save-freq", type=int, help="checkpoint every N steps (default: at the end)")
    parser.add_argument("--num-workers", type=int, help="data-loader processes (0: read in the training process)")
    parser.add_argument("--eval-episodes", type=int, help="evaluation episodes")
    parser.add_argument("--noise-scheduler", choices=NOISE_SCHEDULERS, help="sampler stored in the checkpoint")
    parser.add_argument("--inference-steps", type=int, help="reverse steps (network evaluations) per chunk, stored "
                        "in the checkpoint")
    parser.add_argument("--workdir", type=Path, default=MainJobOptions.workdir, help="where data, checkpoints and "
                        "evaluation results go")
    parser.add_argument("--seed", type=int, help="seed of demos and training (evaluation: seed + "
                        f"{main_job.EVAL_SEED_OFFSET})")
    parser.add_argument("--force-eval", action="store_true", help="re-run the evaluations even if results exist")
    parser.add_argument("--perturbation", default=MainJobOptions.perturbation,
                        type=lambda text: None if text == "none" else text,
                        help="JSON `--env.perturbations` of the second evaluation, on the same seeds (default: "
                        f"{MainJobOptions.perturbation}, a dimmed scene); `none`: no second evaluation")
    options = MainJobOptions(**vars(parser.parse_args(argv)))
    try:
        main_job.check_config_dir(options.config_dir)
        main_job.parse_perturbation(options.perturbation)
    except ValueError as err:
        parser.error(str(err))
    return options


def main(argv: list[str] | None = None) -> None:
    main_job.run(parse_args(argv))


if __name__ == "__main__":
    main()
