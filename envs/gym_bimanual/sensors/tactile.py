"""Fingertip tactile pads: MuJoCo's native ``tactile`` sensor on a 16 x 16 ``plate`` mesh per finger.

Placement (``attach_tactile_pads``, before compilation): for each finger collision geom (a mesh, collided as its
convex hull, or a box) the inner face is the hull face whose outward normal points most nearly at the sibling
finger of the same gripper (largest face within 30 degrees of that direction, with its coplanar neighbours).
The pad is a non-colliding, invisible (group 4), massless plate mesh lying on that face: ``PAD_LENGTH`` along the
finger's long axis starting ``PAD_TIP_MARGIN`` from the fingertip, as wide as the face is at the tip.

Reading: MuJoCo's tactile sensor reports, per taxel, how deep the taxel lies inside a geom the finger is in
contact with (zero when the finger touches nothing). The taxels sit ``SKIN_THICKNESS`` ahead of the collision
surface, a virtual gel skin: a touching object reads ``SKIN_THICKNESS`` plus its penetration where it is
flush with the finger, less where its surface curves away, zero beyond ``SKIN_THICKNESS``. (Taxels exactly on the
surface would read only the micrometre contact penetration of MuJoCo's stiff contacts.) Output: float32
(16, 16, 4) in millimetres, channels ``[L arm L finger, L arm R finger, R arm L finger, R arm R finger]``;
rows run from the fingertip toward the base, columns across the finger.

MuJoCo versions: from 3.9 the sensor's first channel is the largest penetration depth over the touching geoms. From
3.3.5 to 3.8 (the range ``gym-aloha`` and ``dm-control`` 1.0 allow) it is the sum over touching geoms of the pressure
``d / (LEGACY_MAX_DEPTH - d)`` of the signed distance ``d <= 0``; ``TactileReader`` inverts that map, which gives the
same depth exactly wherever one geom reaches a taxel (two geoms reaching one taxel read the depth of their summed
pressure, at least the larger depth).
"""

from __future__ import annotations

import mujoco
import numpy as np

RESOLUTION = 16
"""Taxels per pad side."""
PAD_LENGTH = 0.03
"""Pad extent (m) along the finger, from near the tip toward the base."""
PAD_TIP_MARGIN = 0.0015
"""Gap (m) between the fingertip edge and the pad."""
SKIN_THICKNESS = 0.0005
"""Distance (m) of the taxels ahead of the finger's collision surface (the virtual gel skin)."""
PLATE_THICKNESS = 1e-5
"""z scale (m) of the builtin plate; MuJoCo puts its taxels this far along the plate's -z from the geom frame."""
FACE_CONE_DEG = 30.0
"""Largest angle between a face normal and the direction to the sibling finger for it to count as inner."""


LEGACY_MAX_DEPTH = 0.05
"""``kMaxDepth`` (m) of MuJoCo < 3.9's tactile pressure ``d / (kMaxDepth - d)``."""
REPORTS_DEPTH = tuple(int(part) for part in mujoco.__version__.split(".")[:2]) >= (3, 9)
"""Whether this MuJoCo's tactile sensor reports penetration depth (>= 3.9) rather than the legacy pressure."""


def depth_from_legacy_pressure(pressure: np.ndarray) -> np.ndarray:
    """Penetration depth (m, >= 0) from MuJoCo < 3.9's tactile reading ``p = d / (K - d)``, ``d <= 0``: ``-pK/(1+p)``."""
    pressure = np.clip(pressure, -1.0 + 1e-12, 0.0)
    return 0.0 - pressure * LEGACY_MAX_DEPTH / (1.0 + pressure)


def _hull_in_body_frame(model: mujoco.MjModel, geom: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and outward-wound triangles (F, 3) of a geom's collision hull, in its body's frame."""
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        verts = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        graph = model.mesh_graph[model.mesh_graphadr[mesh] :]
        nv, nf = int(graph[0]), int(graph[1])
        start = 2 + 3 * nv + 3 * nf  # layout: numvert, numface, vert_edgeadr, vert_globalid, edge_localid, faces
        tris = graph[start : start + 3 * nf].reshape(nf, 3)
    elif model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        verts = corners * model.geom_size[geom]
        tris = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])  # fmt: skip
    else:
        raise ValueError(
            f"tactile pads need a mesh or box finger geom; {model.geom(geom).name!r} has type "
            f"{mujoco.mjtGeom(model.geom_type[geom]).name}"
        )
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, model.geom_quat[geom])
    return verts @ rotation.reshape(3, 3).T + model.geom_pos[geom], tris


def _pad_frame(model: mujoco.MjModel, data: mujoco.MjData, geom: int, sibling: int):
    """Pad centre, rotation (columns: plate x, y, z) and half sizes in the finger body's frame."""
    body = model.geom_bodyid[geom]
    body_rot = data.xmat[body].reshape(3, 3)
    closing = body_rot.T @ (data.geom_xpos[sibling] - data.geom_xpos[geom])
    closing /= np.linalg.norm(closing)
    verts, tris = _hull_in_body_frame(model, geom)
    p = verts[tris]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    areas = np.linalg.norm(normals, axis=1)
    normals = normals / np.maximum(areas, 1e-18)[:, None]
    inner = normals @ closing > np.cos(np.deg2rad(FACE_CONE_DEG))
    if not inner.any():
        raise ValueError(f"finger geom {model.geom(geom).name!r} has no face toward its sibling finger")
    normal = normals[np.flatnonzero(inner)[np.argmax(areas[inner])]]
    face = np.unique(tris[inner & (normals @ normal > np.cos(np.deg2rad(1.0)))])
    height = float(np.max(verts @ normal))
    # Long axis: the face's principal direction, pointing toward the fingertip (the end farther from the body
    # origin).
    face_pts = verts[face] - np.outer(verts[face] @ normal, normal)
    centred = face_pts - face_pts.mean(axis=0)
    long_axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    long_axis -= (long_axis @ normal) * normal
    long_axis /= np.linalg.norm(long_axis)
    along = face_pts @ long_axis
    if abs(along.min()) > abs(along.max()):
        long_axis, along = -long_axis, -along
    tip = along.max()
    across_axis = np.cross(normal, long_axis)
    across = face_pts[along > tip - 0.003] @ across_axis
    half_width = max((across.max() - across.min()) / 2, 1e-3)
    centre_along = tip - PAD_TIP_MARGIN - PAD_LENGTH / 2
    centre = (
        long_axis * centre_along
        + across_axis * (across.max() + across.min()) / 2
        + normal * (height + SKIN_THICKNESS - PLATE_THICKNESS)
    )
    # Plate x: from the tip toward the base (rows); plate -z: the outward normal (MuJoCo offsets taxels along -z).
    x_axis, z_axis = -long_axis, -normal
    rotation = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    return centre, rotation, (PAD_LENGTH / 2, half_width)


def attach_tactile_pads(spec: mujoco.MjSpec, finger_geoms: tuple[str, ...]) -> list[str]:
    """Add a pad geom and a ``tactile`` sensor to each finger geom (pairs of consecutive names are the two fingers
    of one gripper). Compiles ``spec`` once to measure the fingers. Returns the sensor names, in order."""
    if len(finger_geoms) % 2:
        raise ValueError(f"finger_geoms must come in pairs (two per gripper), got {len(finger_geoms)}")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    ids = []
    for name in finger_geoms:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise ValueError(f"finger geom {name!r} is not in the model")
        ids.append(gid)
    sensors = []
    for i, (name, gid) in enumerate(zip(finger_geoms, ids)):
        centre, rotation, (half_length, half_width) = _pad_frame(model, data, gid, ids[i ^ 1])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rotation.ravel())
        mesh = spec.add_mesh(name=f"{name}_tactile_plate")
        mesh.make_plate([RESOLUTION, RESOLUTION])
        mesh.scale = [half_length, half_width, PLATE_THICKNESS]
        body = spec.body(model.body(model.geom_bodyid[gid]).name)
        pad = body.add_geom(
            name=f"{name}_tactile_pad",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh.name,
            pos=centre,
            quat=quat,
            contype=0,
            conaffinity=0,
            density=0,
            group=4,
            rgba=[0.9, 0.2, 0.2, 0.0],
        )
        sensor = spec.add_sensor(
            name=f"{name}_tactile",
            type=mujoco.mjtSensor.mjSENS_TACTILE,
            objtype=mujoco.mjtObj.mjOBJ_MESH,
            objname=mesh.name,
            reftype=mujoco.mjtObj.mjOBJ_GEOM,
            refname=pad.name,
        )
        sensors.append(sensor.name)
    return sensors


def tactile_sensor_names(finger_geoms: tuple[str, ...]) -> list[str]:
    """Names ``attach_tactile_pads`` gives the sensors of ``finger_geoms``."""
    return [f"{name}_tactile" for name in finger_geoms]


class TactileReader:
    """Reads the pads of a compiled model as one (16, 16, n_pads) float32 image in millimetres."""

    def __init__(self, model: mujoco.MjModel, finger_geoms: tuple[str, ...]):
        self._slices = []
        for name in tactile_sensor_names(finger_geoms):
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if sid < 0:
                raise ValueError(f"tactile sensor {name!r} is missing: call SensorSuite.attach(spec, config) first")
            adr = int(model.sensor_adr[sid])
            self._slices.append(slice(adr, adr + RESOLUTION * RESOLUTION))  # channel 0 of 3: depth (m)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (RESOLUTION, RESOLUTION, len(self._slices))

    def read(self, data: mujoco.MjData) -> np.ndarray:
        """Penetration depth (mm) per taxel, (16, 16, n_pads), channels last."""
        reading = np.stack(
            [data.sensordata[s].reshape(RESOLUTION, RESOLUTION) for s in self._slices],
            axis=-1,
        )
        depth = reading if REPORTS_DEPTH else depth_from_legacy_pressure(reading)
        return (depth * 1000.0).astype(np.float32)
