"""The MuJoCo model in rerun: every visible geom logged once, body poses per step.

Geometry goes under `world/bodies/<body>/<geom>` (static, in the body's frame); a body's
pose is a `Transform3D` on `world/bodies/<body>`. Only bodies that can move (a joint in
their chain) get poses per step; the rest get one static pose.
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr

#: MuJoCo's viewer shows geom groups 0-2 by default; higher groups hold collision shapes.
VISIBLE_GROUPS = (0, 1, 2)
ROOT = "world/bodies"


def body_paths(model: mujoco.MjModel) -> list[str]:
    names = []
    for i in range(model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}"
        names.append(f"{ROOT}/{i:02d}_{name.replace(' ', '_')}")
    return names


def moving_bodies(model: mujoco.MjModel) -> np.ndarray:
    """Ids of bodies with a joint in their chain to the world."""
    moving = np.zeros(model.nbody, dtype=bool)
    for i in range(1, model.nbody):  # parents come before children in MuJoCo
        moving[i] = model.body_jntnum[i] > 0 or moving[model.body_parentid[i]]
    return np.flatnonzero(moving)


def _quat_xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def log_model(
    model: mujoco.MjModel, data: mujoco.MjData, recording: rr.RecordingStream | None = None
) -> None:
    """Log every visible geom once (static) and the pose of every body that never moves."""
    paths = body_paths(model)
    for g in range(model.ngeom):
        if model.geom_group[g] not in VISIBLE_GROUPS:
            continue
        path = f"{paths[model.geom_bodyid[g]]}/geom{g:03d}"
        rgba = (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
        if model.geom_matid[g] >= 0:
            rgba = (np.clip(model.mat_rgba[model.geom_matid[g]], 0, 1) * 255).astype(np.uint8)
        archetype = _geom_archetype(model, g, rgba)
        if archetype is None:
            continue
        rr.log(
            path,
            rr.Transform3D(translation=model.geom_pos[g], quaternion=_quat_xyzw(model.geom_quat[g])),
            static=True,
            recording=recording,
        )
        rr.log(path, archetype, static=True, recording=recording)
    moving = set(moving_bodies(model).tolist())
    for b in range(model.nbody):
        if b not in moving:
            rr.log(
                paths[b],
                rr.Transform3D(translation=data.xpos[b], quaternion=_quat_xyzw(data.xquat[b])),
                static=True,
                recording=recording,
            )


def _geom_archetype(model: mujoco.MjModel, g: int, rgba: np.ndarray):
    kind, size = model.geom_type[g], model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        vertices, faces = model.mesh_vert[v0 : v0 + nv], model.mesh_face[f0 : f0 + nf]
        return rr.Mesh3D(
            vertex_positions=vertices,
            triangle_indices=faces,
            vertex_normals=vertex_normals(vertices, faces),
            albedo_factor=rgba,
        )
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[rgba], fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # MuJoCo: half-length along local z, centred
        return rr.Capsules3D(
            lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[rgba]
        )
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[rgba], fill_mode="solid")
    return None  # planes, height fields: not drawn


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-vertex normals, the area-weighted mean of the faces around each vertex: rerun shades
    a mesh only when it has them (without, the arm's links draw as one flat, pale shape)."""
    triangles = vertices[faces]
    face_normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals = np.zeros_like(vertices, dtype=np.float64)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(length > 0, length, 1.0)).astype(np.float32)


class PoseBuffer:
    """Collects the poses of the moving bodies step by step; `flush` sends them as columns
    (one `send_columns` per body), which costs far less than one `log` per body per step."""

    def __init__(self, model: mujoco.MjModel, timeline: str = "step"):
        self.ids = moving_bodies(model)
        self.paths = [body_paths(model)[i] for i in self.ids]
        self.timeline = timeline
        self._steps: list[int] = []
        self._pos: list[np.ndarray] = []
        self._quat: list[np.ndarray] = []

    def add(self, step: int, data: mujoco.MjData) -> None:
        self._steps.append(step)
        self._pos.append(data.xpos[self.ids].copy())
        self._quat.append(_quat_xyzw(data.xquat[self.ids]))

    def flush(self, recording: rr.RecordingStream | None = None) -> int:
        """Send what was collected; returns the number of steps sent."""
        if not self._steps:
            return 0
        pos, quat = np.stack(self._pos), np.stack(self._quat)
        steps = np.asarray(self._steps)
        for j, path in enumerate(self.paths):
            rr.send_columns(
                path,
                indexes=[rr.TimeColumn(self.timeline, sequence=steps)],
                columns=rr.Transform3D.columns(translation=pos[:, j], quaternion=quat[:, j]),
                recording=recording,
            )
        n = len(steps)
        self._steps, self._pos, self._quat = [], [], []
        return n
