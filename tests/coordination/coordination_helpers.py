"""Test robots and inputs shared by the coordination tests."""

import torch

from lerobot_hemidiff.coordination import ArmChain

# Each "arm" is three slides (x, y, z) then three hinges (z, y, x): its 6 joints ARE its TCP pose
# T = Trans(x, y, z) Rz Ry Rx relative to its base. The right base is offset and yawed by 90 degrees.
_CARTESIAN_ARM = """
      <body name="{p}/j0"><joint name="{p}/x" type="slide" axis="1 0 0"/>
       <body name="{p}/j1"><joint name="{p}/y" type="slide" axis="0 1 0"/>
        <body name="{p}/j2"><joint name="{p}/z" type="slide" axis="0 0 1"/>
         <body name="{p}/j3"><joint name="{p}/rz" axis="0 0 1"/>
          <body name="{p}/j4"><joint name="{p}/ry" axis="0 1 0"/>
           <body name="{p}/j5"><joint name="{p}/rx" axis="1 0 0"/>
            <site name="{p}/tcp"/>
           </body></body></body></body></body></body>"""
CARTESIAN_MJCF = f"""<mujoco model="cartesian_pair"><compiler angle="radian" boundmass="1e-6" boundinertia="1e-9"/><worldbody>
  <body name="left/base" pos="-0.5 0 0">{_CARTESIAN_ARM.format(p="left")}
  </body>
  <body name="right/base" pos="0.5 0.1 0" euler="0 0 1.5707963267948966">{_CARTESIAN_ARM.format(p="right")}
  </body>
</worldbody></mujoco>"""
CARTESIAN_LEFT = ArmChain("left/base", "left/tcp", (0, 1, 2, 3, 4, 5))
CARTESIAN_RIGHT = ArmChain("right/base", "right/tcp", (7, 8, 9, 10, 11, 12))


def random_joints(n: int, seed: int = 0, scale: float = 1.2) -> torch.Tensor:
    """``(n, 14)`` joint vectors uniform in [-scale, scale] (grippers in [0, 1])."""
    g = torch.Generator().manual_seed(seed)
    q = (torch.rand(n, 14, generator=g) * 2 - 1) * scale
    q[:, [6, 13]] = torch.rand(n, 2, generator=g)
    return q


def cartesian_joints(left_local: torch.Tensor, right_local: torch.Tensor) -> torch.Tensor:
    """``(..., 14)`` Cartesian-robot joints putting each TCP at the given ``(..., 4, 4)`` pose in its base frame."""
    from pytorch_kinematics.transforms import matrix_to_euler_angles

    def arm(T):
        return torch.cat([T[..., :3, 3], matrix_to_euler_angles(T[..., :3, :3], "ZYX")], -1)

    gripper = torch.zeros(*left_local.shape[:-2], 1)
    return torch.cat([arm(left_local), gripper, arm(right_local), gripper], -1)


def random_rotations(n: int, seed: int = 0) -> torch.Tensor:
    """``(n, 3, 3)`` uniformly random rotations."""
    from pytorch_kinematics.transforms import random_rotations as pk_random_rotations

    torch.manual_seed(seed)
    return pk_random_rotations(n)


def pose(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """``(..., 4, 4)`` homogeneous transforms."""
    T = torch.zeros(*rotation.shape[:-2], 4, 4)
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = rotation, translation, 1.0
    return T


def rotation_about(axis, angle) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` by ``angle`` (rad) about ``axis`` (normalised here)."""
    from pytorch_kinematics.transforms.rotation_conversions import (
        axis_and_angle_to_matrix_33,
    )

    axis = torch.nn.functional.normalize(torch.as_tensor(axis, dtype=torch.float32), dim=-1)
    return axis_and_angle_to_matrix_33(axis, torch.as_tensor(angle, dtype=torch.float32).expand(axis.shape[:-1]))


def write_lerobot_dataset(root, actions, states):
    """A LeRobot (v3) dataset at ``root`` with float32 ``action`` and ``observation.state`` per episode."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {key: {"dtype": "float32", "shape": (14,), "names": None} for key in ("action", "observation.state")}
    dataset = LeRobotDataset.create("local/coordination_test", fps=10, features=features, root=root, use_videos=False)
    for episode_actions, episode_states in zip(actions, states):
        for a, s in zip(episode_actions, episode_states):
            dataset.add_frame({"action": a, "observation.state": s, "task": "test"})
        dataset.save_episode()
    dataset.finalize()
    return dataset
