"""What the point-cloud expert sees per sensor setting, and how well an encoder locates the handles from 30 scenes.

The cloud's make-up, and how precisely a small encoder trained on the demos' few scenes locates the tray's handles
in new ones.

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.pointcloud_diagnosis

1. **Make-up.** For each setting (camera image size, env points, the env's crop box), over `--scenes` LiftTray
   resets: the distinct points of the cloud, and how many lie on the table top, the tray and its two handle posts
   (from the privileged tray pose).
2. **Few-shot localisation.** The LiftTray reset scenes of the demos' seeds (0-29, as `hemidiff-demos` records them)
   train an encoder plus a Linear head to regress both handles' xy; the error is measured on `--scenes` new resets
   (seeds from 5,000). Encoders: the DP3 point-cloud encoder on xyz (`PointCloudEncoder`) per setting, and the
   protocol's RGB encoder (`RgbEncoder`: ResNet-18, spatial softmax, the 44x60 random crop) on the 48x64 image as
   the reference. Every encoder gets the same optimiser, learning rate and steps, over `--train-seeds` seeds.

3. **Make-up through a demo** (`--sections phases`). Scripted LiftTray demos (`--demos`, seeds from 0), each frame's
   cloud counted per phase of the expert (approach, descend, grasp, lift): how many points the tray and its posts
   keep once the grippers are over them, from the top camera alone and fused with both wrist cameras.

This isolates perception from control: a setting whose handles cannot be located from 30 scenes cannot give a
policy that grasps them. Results: `benchmarks/results/pointcloud_diagnosis/` (sections `localisation`, `phases`).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import torch
from gym_bimanual.constants import CAMERAS

from benchmarks import schema
from benchmarks.reproduce.parity import ABOVE_TABLE

SUITE = "pointcloud_diagnosis"
TITLE = "What the point-cloud expert sees: the cloud's make-up and few-shot handle localisation"
DESCRIPTION = ("Perception isolated from control, on LiftTray: how much of the point cloud shows the tray and its "
               "handles under each sensor setting, and how precisely an encoder trained on the demos' 30 scenes "
               "locates the handles in new ones (`python -m benchmarks.pointcloud_diagnosis`).")
COLUMNS = [
    schema.column("setting"),
    schema.column("encoder"),
    schema.column("distinct", "distinct points", "{distinct:.0f}"),
    schema.column("table_top", "on the table top", "{table_top:.0f}"),
    schema.column("tray", "on the tray", "{tray:.0f}"),
    schema.column("posts", "on the handle posts", "{posts:.1f}"),
    schema.column("mean_rmse_mm", "handle xy error, mm (mean over inits)", "{mean_rmse_mm:.1f}"),
    schema.column("rmse_mm", "per init, mm"),
]

DEMO_SEEDS = range(30)
"""The reset seeds of the `cpu` protocol's 30 LiftTray demos."""
NEW_SEED = 5000
"""First reset seed of the scenes the encoders are tested on (no demo or evaluation uses them)."""
PHASE_COLUMNS = [
    schema.column("setting"),
    schema.column("phase", "demo phase"),
    schema.column("frames"),
    schema.column("tray", "on the tray", "{tray:.0f}"),
    schema.column("posts", "on the handle posts", "{posts:.1f}"),
]
SETTINGS = {
    "protocol (48x64, 128 points, table kept)": ((48, 64), 128, None),
    "48x64, 128 points sampled above the table": ((48, 64), 128, ABOVE_TABLE),
    "48x64, 512 points sampled above the table": ((48, 64), 512, ABOVE_TABLE),
    "96x128, 512 points sampled above the table": ((96, 128), 512, ABOVE_TABLE),
}
"""Setting -> (camera image size, points per cloud, the env's crop box: None = its default, which keeps the table)."""
PHASE_SETTINGS = {
    "top, 48x64": ((48, 64), ("top",)),
    "top, 96x128": ((96, 128), ("top",)),
    "top + both wrists, 48x64": ((48, 64), CAMERAS),
}
"""Setting -> (camera image size, cameras fused), each with 512 points sampled above the table."""
TABLE_TOP_BAND = 0.004
"""Points below this height (m) are on the table top (its surface is z = 0)."""


def make_env(image_size, num_points, box, modalities, cameras=("top",)):
    import gym_bimanual  # noqa: F401
    import gymnasium as gym

    extra = {} if box is None else {"workspace_box": (tuple(box[0]), tuple(box[1]))}
    return gym.make("gym_bimanual/LiftTray-v0", modalities=modalities, cameras=tuple(cameras), image_size=image_size,
                    num_points=num_points, **extra)


def scenes(env, seeds, key: str):
    """(observations of `key`, both handles' xy (S, 4), tray poses (S, 7)) at the reset of each seed."""
    obs, handles, poses = [], [], []
    for seed in seeds:
        o, _ = env.reset(seed=seed)
        state = env.unwrapped.privileged_state()
        obs.append(o["pixels"]["top"] if key == "rgb" else o["pointcloud"][:, :3])
        handles.append(np.concatenate([state["left_handle"][:2], state["right_handle"][:2]]))
        poses.append(state["tray_pose"])
    return np.stack(obs), np.stack(handles).astype(np.float32), np.stack(poses)


def make_up(clouds: np.ndarray, poses: np.ndarray) -> dict:
    """Mean per cloud: distinct points, and points on the table top, the tray (plate and posts) and the posts."""
    from gym_bimanual.geometry import quat_to_mat
    from gym_bimanual.tasks.lift_tray import PLATE_HALF, POST_HALF, POST_X

    counts = []
    for xyz, pose in zip(clouds, poses, strict=True):
        local = (xyz - pose[:3]) @ quat_to_mat(pose[3:])  # the tray's own frame
        margin = 0.005
        on_tray = ((np.abs(local[:, 0]) < POST_X + POST_HALF[0] + margin)
                   & (np.abs(local[:, 1]) < PLATE_HALF[1] + margin)
                   & (xyz[:, 2] > TABLE_TOP_BAND) & (local[:, 2] < 2 * POST_HALF[2]))
        on_posts = on_tray & (np.abs(np.abs(local[:, 0]) - POST_X) < POST_HALF[0] + margin) & (
            np.abs(local[:, 1]) < POST_HALF[1] + margin)
        counts.append([len(np.unique(xyz.round(5), axis=0)), (xyz[:, 2] < TABLE_TOP_BAND).sum(), on_tray.sum(),
                       on_posts.sum()])
    mean = np.mean(counts, axis=0)
    return {k: round(float(v), 1) for k, v in zip(("distinct", "table_top", "tray", "posts"), mean, strict=True)}


def localisation_error_mm(encoder, train_x, train_y, test_x, test_y, steps: int, lr: float) -> float:
    """Train `encoder` + Linear on (train_x, train_y) (targets standardised), RMSE (mm) on the test scenes."""
    head = torch.nn.Linear(encoder.output_dim, train_y.shape[1])
    mean, std = train_y.mean(0), train_y.std(0)
    optimiser = torch.optim.AdamW([*encoder.parameters(), *head.parameters()], lr=lr, weight_decay=1e-4)
    encoder.train()
    for _ in range(steps):
        loss = ((head(encoder(train_x)) - (train_y - mean) / std) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    encoder.eval()
    with torch.no_grad():
        prediction = head(encoder(test_x)) * std + mean
    return float(((prediction - test_y) ** 2).mean().sqrt()) * 1000


def point_inputs(clouds: np.ndarray, box) -> torch.Tensor:
    """xyz mapped from the crop box (the env's default box when None) to [-1, 1], as the expert's sampler does."""
    from gym_bimanual.constants import WORKSPACE_BOX

    low, high = (np.asarray(b, np.float32) for b in (box or WORKSPACE_BOX))
    return torch.tensor(2 * (clouds - low) / (high - low) - 1)


def image_inputs(images: np.ndarray) -> torch.Tensor:
    """(S, 1, 3, H, W) images scaled to about [-2, 2], as a mean-std normalisation does."""
    return ((torch.tensor(images).permute(0, 3, 1, 2).float() / 255 - 0.5) / 0.25)[:, None]


def phase_make_up(demos: int) -> list[dict]:
    """Per `PHASE_SETTINGS` entry and phase of the scripted expert: frames, and the mean points on the tray and on
    its posts, over `demos` scripted demos (seeds 0..demos-1)."""
    from gym_bimanual.scripted import make_expert

    rows = []
    for label, (size, cameras) in PHASE_SETTINGS.items():
        env = make_env(size, 512, ABOVE_TABLE, ("pointcloud",), cameras)
        counts: dict[str, list[dict]] = {}
        for seed in range(demos):
            expert = make_expert(env, np.random.default_rng(seed))
            expert.reset()
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                action = expert(obs)  # the phase this frame is acted on in
                pose = env.unwrapped.privileged_state()["tray_pose"]
                counts.setdefault(expert.phase, []).append(make_up(obs["pointcloud"][None, :, :3], pose[None]))
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
        env.close()
        for phase, frames in counts.items():
            rows.append({"setting": label, "phase": phase, "frames": len(frames),
                         **{k: float(np.mean([f[k] for f in frames])) for k in ("tray", "posts")}})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", nargs="+", choices=["localisation", "phases"],
                        default=["localisation", "phases"])
    parser.add_argument("--scenes", type=int, default=200, help="new reset scenes to test on")
    parser.add_argument("--train-seeds", type=int, default=2, help="encoder initialisations per row")
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--demos", type=int, default=5, help="scripted demos counted per phase (`phases`)")
    args, run = schema.start(parser, SUITE, argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    if "phases" in args.sections:
        rows = phase_make_up(args.demos)
        section = schema.section(
            "phases", "The cloud's make-up through a scripted demo", PHASE_COLUMNS, rows,
            provenance=run.finish(),
            settings={"task": "LiftTray-v0 easy", "points": 512, "crop": "above the table, before sampling",
                      "demos": f"scripted, seeds 0-{args.demos - 1}"},
            description="Mean points per cloud on the tray and on its handle posts (the posts' boxes with 5 mm of "
                        "margin: the post and the fingers closing on it) in each phase of the scripted expert.")
        schema.merge(args.results, SUITE, TITLE, section, description=DESCRIPTION)
    if "localisation" in args.sections:
        localisation(args, run)


def localisation(args: argparse.Namespace, run) -> None:
    """The `localisation` section (module doc, 1 and 2)."""
    from lerobot_hemidiff.encoders import PointCloudEncoder, RgbEncoder

    test_seeds = range(NEW_SEED, NEW_SEED + args.scenes)

    def localise(build, train_x, train_y, test_x, test_y):
        errors = []
        for seed in range(args.train_seeds):
            torch.manual_seed(seed)
            errors.append(localisation_error_mm(build(), train_x, torch.tensor(train_y), test_x, torch.tensor(test_y),
                                                args.steps, args.lr))
        return {"rmse_mm": ", ".join(f"{e:.1f}" for e in errors), "mean_rmse_mm": float(np.mean(errors))}

    rows = []
    for label, (size, points, box) in SETTINGS.items():
        env = make_env(size, points, box, ("pointcloud",))
        train_clouds, train_y, _ = scenes(env, DEMO_SEEDS, "pointcloud")
        test_clouds, test_y, test_poses = scenes(env, test_seeds, "pointcloud")
        env.close()
        rows.append({
            "setting": label, "encoder": "DP3 point-cloud encoder, xyz", **make_up(test_clouds, test_poses),
            **localise(lambda: PointCloudEncoder(3, 64), point_inputs(train_clouds, box), train_y,
                       point_inputs(test_clouds, box), test_y),
        })
        print(json.dumps(rows[-1]), flush=True)
    env = make_env((48, 64), 128, None, ("rgb",))
    train_images, train_y, _ = scenes(env, DEMO_SEEDS, "rgb")
    test_images, test_y, _ = scenes(env, test_seeds, "rgb")
    env.close()
    rows.append({
        "setting": "the protocol's 48x64 image", "encoder": "RGB: ResNet-18, spatial softmax, 44x60 random crop",
        **localise(lambda: RgbEncoder((3, 48, 64), 1, 64, crop_shape=(44, 60)), image_inputs(train_images), train_y,
                   image_inputs(test_images), test_y),
    })
    print(json.dumps(rows[-1]), flush=True)
    settings = {"task": "LiftTray-v0 easy", "camera": "top", "train_scenes": f"reset seeds {DEMO_SEEDS.start}-"
                f"{DEMO_SEEDS.stop - 1} (the demos')", "test_scenes": f"{args.scenes} resets from seed {NEW_SEED}",
                "steps": args.steps, "lr": args.lr, "optimiser": "AdamW, weight decay 1e-4, full batch",
                "train_seeds": args.train_seeds}
    spread = float(test_y.std(0).mean()) * 1000
    section = schema.section(
        "localisation", "The cloud's make-up and the handles located from the demos' 30 scenes", COLUMNS, rows,
        provenance=run.finish(), settings=settings, extra={"handle_xy_std_mm": spread},
        description="Points per cloud (mean over the test scenes) and the RMSE of both handles' xy predicted by "
                    "an encoder + Linear trained on the 30 demo scenes, on new scenes. Predicting the mean scene "
                    f"errs by {spread:.1f} mm.")
    schema.merge(args.results, SUITE, TITLE, section, description=DESCRIPTION)


if __name__ == "__main__":
    main()
