"""The painted gripper's visual meshes (hand + two fingers) posed in the world.

Built from the *compiled* model (``model.mesh_vert``/``mesh_face`` with ``geom_xpos``/
``geom_xmat``): MuJoCo re-centres meshes at compile time, so raw STL vertices would need the
compile-time offset; the compiled data and the compiled geom poses always agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRIPPER_VISUAL_GEOMS = ("gripper0_right_hand_visual", "gripper0_right_finger1_visual", "gripper0_right_finger2_visual")


@dataclass
class PosedMesh:
    geom_name: str
    vertices_m: np.ndarray  # (V, 3) world frame
    faces: np.ndarray  # (F, 3) int


def posed_gripper_meshes(sim, geom_names=GRIPPER_VISUAL_GEOMS) -> list[PosedMesh]:
    model, data = sim.model, sim.data
    meshes = []
    for name in geom_names:
        gid = model.geom_name2id(name)
        mid = int(model.geom_dataid[gid])
        if mid < 0:
            raise ValueError(f"geom {name!r} is not a mesh geom")
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        local = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float64)
        rot = np.asarray(data.geom_xmat[gid], dtype=np.float64).reshape(3, 3)
        world = local @ rot.T + np.asarray(data.geom_xpos[gid], dtype=np.float64)
        meshes.append(PosedMesh(name, world, np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int64)))
    return meshes


def distance_to_gripper_surface_m(sim, points_world_m: np.ndarray) -> np.ndarray:
    """Exact distance from each point to the nearest gripper visual-mesh triangle (Open3D)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in posed_gripper_meshes(sim):
        scene.add_triangles(
            o3d.core.Tensor(mesh.vertices_m.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32))
        )
    query = o3d.core.Tensor(np.asarray(points_world_m, dtype=np.float32))
    return scene.compute_distance(query).numpy().astype(np.float64)
