"""The contract's 10-D vectors from and to robosuite: the tool state a scene is in, and the
absolute OSC_POSE action a policy or a label sends it (the converter, the rollout env, the ``ilc``
rule's free-space arm and the benchmarks all step robosuite through these)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_precise_labels.contract import ACTION_DIM
from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix, rot6d_from_rotvec
from lerobot_precise_labels.sim.ground_truth import ToolState


def state_vector(tool: ToolState) -> np.ndarray:
    return np.concatenate([tool.pos_m, rot6d_from_matrix(tool.rot), [tool.opening_m]]).astype(np.float32)


def action_vector(env_action: np.ndarray) -> np.ndarray:
    """robosuite absolute OSC action [pos, rotvec, gripper] -> [pos, 6D, gripper]."""
    a = np.asarray(env_action, dtype=np.float64)
    return np.concatenate([a[:3], rot6d_from_rotvec(a[3:6]), [a[6]]]).astype(np.float32)


def robosuite_action(action: np.ndarray) -> np.ndarray:
    """10-D policy action [pos, 6D, gripper] -> robosuite absolute OSC [pos, rotvec, gripper].

    Inverse of :func:`action_vector`; the rollout env and the ``ilc`` rule's free-space arm both
    step robosuite through it. A non-finite or degenerate (zero or parallel columns) 6D rotation
    raises ``ValueError``: sending NaN to the controller would silently wreck the simulation.
    """
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"expected a {ACTION_DIM}-D action [pos(3), rot6d(6), gripper], got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"non-finite action {a.tolist()}")
    c0, c1 = a[3:6], a[6:9]
    n0 = np.linalg.norm(c0)
    if n0 < 1e-9 or np.linalg.norm(c1 - (c0 @ c1) / n0**2 * c0) < 1e-9 * max(1.0, np.linalg.norm(c1)):
        raise ValueError(f"degenerate 6D rotation {a[3:9].tolist()} (zero or parallel columns)")
    rotvec = Rotation.from_matrix(matrix_from_rot6d(a[3:9])).as_rotvec()
    return np.concatenate([a[:3], rotvec, [np.clip(a[9], -1.0, 1.0)]])
