"""Rotation representations shared by conversion, labelling and the policy's state/action.

The 6D representation is the first two *columns* of the rotation matrix,
``[R[:, 0], R[:, 1]]`` (Zhou et al., 2019): continuous, unlike quaternions or rotation
vectors, which is why the policy's state and action use it. Decoding re-orthonormalises with
Gram-Schmidt, so a network's slightly-off output still maps to a rotation.
"""

from __future__ import annotations

import numpy as np


def _rotation():
    """scipy's ``Rotation`` (scipy.spatial takes seconds to import: only when a rotation is converted)."""
    from scipy.spatial.transform import Rotation

    return Rotation


def rot6d_from_matrix(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): first column then second column."""
    rot = np.asarray(rot)
    return np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)


def matrix_from_rot6d(r6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two stored columns."""
    r6 = np.asarray(r6, dtype=np.float64)
    a, b = r6[..., :3], r6[..., 3:6]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(x * b, axis=-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def rot6d_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    return rot6d_from_matrix(_rotation().from_rotvec(np.asarray(rotvec, dtype=np.float64)).as_matrix())


def rot6d_from_quat_xyzw(quat_xyzw: np.ndarray) -> np.ndarray:
    return rot6d_from_matrix(_rotation().from_quat(np.asarray(quat_xyzw, dtype=np.float64)).as_matrix())


def rotvec_from_rot6d(r6: np.ndarray) -> np.ndarray:
    return _rotation().from_matrix(matrix_from_rot6d(r6)).as_rotvec()


def rotvec_between(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking one (3, 3) rotation ``R`` to ``R_target``, in numpy
    (an inverse-kinematics step calls it per iteration, where scipy's per-call cost shows)."""
    dR = R_target @ R.T
    cos = np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    if angle < 1e-9:
        return np.zeros(3)
    axis = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
    n = np.linalg.norm(axis)
    if n < 1e-9:  # a half turn: any axis orthogonal to the motion; take the largest diagonal's
        k = int(np.argmax(np.diag(dR)))
        axis = np.sqrt(np.maximum((np.diag(dR) + 1.0) / 2.0, 0.0))
        axis[k] = max(axis[k], 1e-9)
        return axis / np.linalg.norm(axis) * angle
    return axis / n * angle


def world_rotvec_between(rot_a: np.ndarray, rot_b: np.ndarray) -> np.ndarray:
    """(T, 3) world-frame rotation vectors of ``R_a R_b^T`` for (T, 3, 3) rotations: the turn
    that takes ``rot_b`` to ``rot_a``."""
    return _rotation().from_matrix(np.einsum("tab,tcb->tac", rot_a, rot_b)).as_rotvec()


def rotation_angle_deg(rot_a: np.ndarray, rot_b: np.ndarray) -> np.ndarray:
    """Angle of the relative rotation between two (..., 3, 3) rotations, in degrees."""
    rel = np.swapaxes(rot_a, -1, -2) @ rot_b
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose_matrices(state: np.ndarray) -> np.ndarray:
    """[N, 4, 4] world-from-tool poses from [N, >= 9] states (position, 6D rotation, ...)."""
    state = np.asarray(state, dtype=np.float64)
    T = np.tile(np.eye(4), (len(state), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = matrix_from_rot6d(state[:, 3:9]), state[:, :3]
    return T
