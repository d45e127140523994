"""The gripper's CAD model as dense surface points in the tool (grip-site) frame.

Built from the Panda gripper's own meshes (robosuite's ``PandaGripper`` compiled on its own,
not the recorded scene, shipped as ``assets/panda_gripper_mesh.npz`` so labelling never loads
the simulator; sim/gripper_cad.py makes the file): hand plus two fingers, sampled area-uniformly (vertices alone are
far too sparse). The fingers slide along the tool's x axis, so the model at any opening is
the hand points plus the finger points shifted by +-opening/2: one set of samples serves every
opening, and the opening can be fitted as one extra degree of freedom.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

HAND, FINGER1, FINGER2 = "hand_visual", "finger1_visual", "finger2_visual"
MAX_OPENING_M = 0.08
MESH_FILE = Path(__file__).with_name("assets") / "panda_gripper_mesh.npz"


@dataclass(frozen=True)
class GripperModel:
    hand_points: np.ndarray  # (N, 3) tool frame
    hand_normals: np.ndarray
    finger1_points_closed: np.ndarray  # (M, 3) at opening 0
    finger1_normals: np.ndarray
    finger2_points_closed: np.ndarray
    finger2_normals: np.ndarray
    finger1_axis: np.ndarray  # unit direction finger 1 moves as the gripper opens (tool frame)

    @property
    def finger_region_min_z(self) -> float:
        """Tool-frame z above which (towards the finger tips) a point belongs to a finger, not the hand."""
        return float(self.hand_points[:, 2].max()) - 0.002

    def points(self, opening_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(points, normals) of the whole gripper at an opening, tool frame."""
        shift = 0.5 * float(opening_m) * self.finger1_axis
        pts = np.concatenate([self.hand_points, self.finger1_points_closed + shift, self.finger2_points_closed - shift])
        nrm = np.concatenate([self.hand_normals, self.finger1_normals, self.finger2_normals])
        return pts, nrm


def _sample_triangles(vertices: np.ndarray, faces: np.ndarray, spacing_m: float, rng) -> tuple[np.ndarray, np.ndarray]:
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    n = max(1, int(area.sum() / spacing_m**2))
    idx = rng.choice(len(faces), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[idx]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[idx] / np.maximum(np.linalg.norm(cross[idx], axis=1, keepdims=True), 1e-12)
    return pts, normals


def load_gripper_mesh(path: Path = None) -> dict[str, np.ndarray]:
    """The shipped meshes (sim/gripper_cad.py makes the file from robosuite's ``PandaGripper``)."""
    path = Path(path or MESH_FILE)
    try:
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as e:
        raise FileNotFoundError(f"{path}: the gripper's meshes are missing or damaged ({e}); reinstall the "
                                "package or run `python -m lerobot_precise_labels.sim.gripper_cad`") from e


@lru_cache(maxsize=4)
def panda_gripper_model(spacing_m: float = 0.0015, seed: int = 0) -> GripperModel:
    """Dense surface samples of the Panda gripper (robosuite's meshes, shipped as data), tool frame."""
    mesh = load_gripper_mesh()
    rng = np.random.default_rng(seed)
    samples = {geom: _sample_triangles(mesh[f"{geom}_vertices"], mesh[f"{geom}_faces"], spacing_m, rng)
               for geom in (HAND, FINGER1, FINGER2)}
    return GripperModel(
        hand_points=samples[HAND][0], hand_normals=samples[HAND][1],
        finger1_points_closed=samples[FINGER1][0], finger1_normals=samples[FINGER1][1],
        finger2_points_closed=samples[FINGER2][0], finger2_normals=samples[FINGER2][1],
        finger1_axis=mesh["finger1_axis"],
    )
