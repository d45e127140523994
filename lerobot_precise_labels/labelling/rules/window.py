"""The engine every window rule shares: linear filters over a window of local coordinates.

A window rule's setpoint is ``pose[t]`` plus a weighted sum of the neighbouring poses' offsets
from it (position offsets, and rotation vectors ``log(R[t+j] R[t]^T)`` in the world frame), so
one function, :func:`apply_window_filter`, runs every such rule; a rule is its filter weights.
The ``fitted`` rule's weights come from TD data (:func:`fit_window_model`, saved as a
:class:`WindowModel`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_precise_labels.geometry import world_rotvec_between
from lerobot_precise_labels.labelling.rules.base import GripperLeads

MODEL_FORMAT = "lerobot-precise-labels/linear-window-action-model/v1"


@dataclass
class WindowFilter:
    """``setpoint[t] - pose[t] = sum_j w[j] * (pose[t + offsets[j]] - pose[t])`` (+ bias), per
    position axis; the same with rotation vectors ``log(R[t+j] R[t]^T)`` for rotation."""

    offsets: np.ndarray  # (J,) int frame offsets
    position_weights: np.ndarray  # (J,)
    rotation_weights: np.ndarray  # (J,)
    position_bias_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        self.offsets = np.asarray(self.offsets, dtype=int)
        self.position_weights = np.asarray(self.position_weights, dtype=np.float64)
        self.rotation_weights = np.asarray(self.rotation_weights, dtype=np.float64)
        self.position_bias_m = np.asarray(self.position_bias_m, dtype=np.float64)


def window_coordinates(pos_m: np.ndarray, rot: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3) position offsets and (T, J, 3) world-frame rotation vectors of frame t+j
    relative to frame t; frames past either end repeat the end frame (the tool rests there)."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: 2 s of import, only when labels are built

    T = len(pos_m)
    idx = np.clip(np.arange(T)[:, None] + np.asarray(offsets)[None, :], 0, T - 1)
    dpos = pos_m[idx] - pos_m[:, None, :]
    rel = np.einsum("tjab,tcb->tjac", rot[idx], rot)  # R[t+j] R[t]^T
    drot = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(T, len(offsets), 3)
    return dpos, drot


def apply_window_filter(pos_m: np.ndarray, rot: np.ndarray, filt: WindowFilter) -> tuple[np.ndarray, np.ndarray]:
    """Setpoint positions (T, 3) and rotations (T, 3, 3) of a trajectory under a window filter."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: 2 s of import, only when labels are built

    dpos, drot = window_coordinates(pos_m, rot, filt.offsets)
    goal_pos = pos_m + np.einsum("tjc,j->tc", dpos, filt.position_weights) + filt.position_bias_m
    goal_rotvec = np.einsum("tjc,j->tc", drot, filt.rotation_weights)
    goal_rot = Rotation.from_rotvec(goal_rotvec).as_matrix() @ rot
    return goal_pos, goal_rot


@dataclass
class WindowModel:
    """A fitted linear window model (``fit-action-model``), saved as JSON."""

    offsets: list[int]
    position_weights: list[float]
    rotation_weights: list[float]
    position_bias_m: list[float]
    gripper_lead_frames: int  # closing
    fitted_on: dict = field(default_factory=dict)  # provenance: dataset, episodes, frames
    held_out: dict = field(default_factory=dict)  # error on TD episodes the fit did not see
    # opening; None in model files from before the release lead: the closing lead served both
    gripper_release_lead_frames: int | None = None

    def gripper_leads(self) -> GripperLeads:
        release = self.gripper_lead_frames if self.gripper_release_lead_frames is None else self.gripper_release_lead_frames
        return GripperLeads(int(self.gripper_lead_frames), int(release))

    def filter(self) -> WindowFilter:
        return WindowFilter(self.offsets, self.position_weights, self.rotation_weights, self.position_bias_m)

    def to_dict(self) -> dict:
        return {"format": MODEL_FORMAT, **asdict(self)}

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Path) -> WindowModel:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a readable action model ({e})") from e
        if d.pop("format", None) != MODEL_FORMAT:
            raise ValueError(f"{path}: not an action model of format {MODEL_FORMAT!r}")
        return cls(**d)


def fit_window_model(episodes: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                     offsets: np.ndarray, position_noise_m: float = 0.0, rotation_noise_rad: float = 0.0
                     ) -> WindowFilter:
    """Least-squares weights from TD episodes ``(pos (T,3), rot (T,3,3), goal_pos, goal_rot)``.

    One weight per offset, shared by the three axes (the controller is isotropic in its unit-
    mass task space), plus a per-axis position bias (gravity sag, a constant tool-frame offset).
    The fit minimises the expected setpoint error when the poses it is applied to carry white
    noise of ``position_noise_m`` / ``rotation_noise_rad`` per axis: with noise n on every pose
    the prediction error gains ``n[t] (1 - sum w) + sum_j w_j n[t+j]``, whose variance adds
    ``N sigma^2 ((1 - 1'w)^2 + w'w)`` to the squared error (an exact ridge, no tuning). Fitted on
    true TD poses without it, the weights oscillate and amplify 1 mm of noise to about 5 mm.
    """
    offsets = np.asarray(offsets, dtype=int)
    if np.any(offsets == 0):
        raise ValueError("offsets must not include 0 (the pose itself is the origin of the window)")
    J = len(offsets)
    rows_p, rows_r, y_p, y_r = [], [], [], []
    for pos, rot, gpos, grot in episodes:
        dpos, drot = window_coordinates(pos, rot, offsets)
        rows_p.append(dpos.transpose(0, 2, 1).reshape(-1, J))  # (T*3, J): one row per frame and axis
        y_p.append((gpos - pos).reshape(-1))
        rows_r.append(drot.transpose(0, 2, 1).reshape(-1, J))
        y_r.append(world_rotvec_between(grot, rot).reshape(-1))
    Xp, yp, Xr, yr = map(np.concatenate, (rows_p, y_p, rows_r, y_r))

    def noise_terms(sigma: float, n_rows: int, size: int) -> tuple[np.ndarray, np.ndarray]:
        G, h = np.zeros((size, size)), np.zeros(size)
        G[:J, :J] = n_rows * sigma**2 * (np.eye(J) + np.ones((J, J)))
        h[:J] = n_rows * sigma**2
        return G, h

    bias = np.tile(np.eye(3), (len(Xp) // 3, 1))  # per-axis bias columns
    A = np.concatenate([Xp, bias], axis=1)
    G, h = noise_terms(position_noise_m, len(A), J + 3)
    wp = np.linalg.solve(A.T @ A + G + 1e-12 * np.eye(J + 3), A.T @ yp + h)
    G, h = noise_terms(rotation_noise_rad, len(Xr), J)
    wr = np.linalg.solve(Xr.T @ Xr + G + 1e-12 * np.eye(J), Xr.T @ yr + h)
    return WindowFilter(offsets, wp[:J], wr, wp[J:])
