"""A temporal smoother over the estimated pose track (local polynomial, Savitzky-Golay).

Each frame's pose is replaced by the value at t of a polynomial of degree ``polyorder``
fitted to the ``window_frames`` poses centred on t, in the window engine's local coordinates
(position offsets and rotation vectors relative to frame t; ``actions.apply_window_filter``),
so it runs on SE(3) without gimbal or sign problems. Within half a window of an episode's
ends the window is shifted to lie inside the episode and the polynomial is evaluated off
centre (as ``scipy.signal.savgol_filter(mode="interp")`` does), so a cut episode that ends
mid-motion is not pulled towards a resting end frame.

Why these numbers (lift, stack and square iiwa episodes, 409 frames, ``structured_light`` +
1.5 mm / 0.15 deg calibration error + self-calibration; ``runs`` of benchmarks/labeling.py):
window 9 / order 2 takes rotation from 0.40 to 0.23 deg median (p95 0.84 -> 0.48) and
position p95 from 2.20 to 2.02 mm, while the same filter moves the true trajectories by at
most 0.27 mm and 0.014 deg (median 0.05 mm; the same on 20-frame cuts that end mid-motion):
fast motion and contacts stay where they are.
Wider windows start to bend the true trajectory (11: 0.53 mm max, 15: p95 error grows).
Position's median hardly moves (1.59 -> 1.49 mm): what remains is a constant offset common
to all frames (the cameras' average calibration error, which the tool cannot observe), not
noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_precise_labels.labelling.rules.window import WindowFilter, apply_window_filter


@dataclass
class PoseSmoothingConfig:
    # poses in the polynomial's window (odd; 1 = off: the tracker's poses as they are)
    window_frames: int = 9
    polyorder: int = 2

    def __post_init__(self):
        if self.window_frames < 1 or self.window_frames % 2 == 0:
            raise ValueError(f"--labeller.pose_smoothing.window_frames must be odd and >= 1, got {self.window_frames}")
        if self.window_frames > 1 and not 0 <= self.polyorder < self.window_frames:
            raise ValueError(f"--labeller.pose_smoothing.polyorder must be in [0, {self.window_frames - 1}], "
                             f"got {self.polyorder}")

    @property
    def enabled(self) -> bool:
        return self.window_frames > 1


def smoothing_filter(cfg: PoseSmoothingConfig) -> WindowFilter:
    """The window weights of the polynomial's value at the window's centre."""
    h = cfg.window_frames // 2
    offsets = np.arange(-h, h + 1)
    w = np.linalg.pinv(np.vander(offsets.astype(float), cfg.polyorder + 1, increasing=True))[0]
    keep = offsets != 0  # offset 0's local coordinate is 0: its weight multiplies nothing
    return WindowFilter(offsets=offsets[keep], position_weights=w[keep], rotation_weights=w[keep])


def _local_fit(pos_m: np.ndarray, rot: np.ndarray, t: int, lo: int, w: int, polyorder: int):
    """The polynomial through frames lo .. lo+w-1, evaluated at frame t (local coordinates of t)."""
    from scipy.spatial.transform import Rotation  # seconds of import: only when a track is smoothed

    offsets = np.arange(lo, lo + w) - t
    weights = np.linalg.pinv(np.vander(offsets.astype(float), polyorder + 1, increasing=True))[0]
    dpos = pos_m[lo:lo + w] - pos_m[t]
    drot = Rotation.from_matrix(rot[lo:lo + w] @ rot[t].T).as_rotvec()
    return pos_m[t] + weights @ dpos, Rotation.from_rotvec(weights @ drot).as_matrix() @ rot[t]


def smooth_track(pos_m: np.ndarray, rot: np.ndarray, cfg: PoseSmoothingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed positions (T, 3) and rotations (T, 3, 3); unchanged when the smoother is off."""
    pos_m, rot = np.asarray(pos_m, np.float64), np.asarray(rot, np.float64)
    n = len(pos_m)
    w = min(cfg.window_frames, n if n % 2 else n - 1)  # an episode shorter than the window: all of it
    if not cfg.enabled or w <= cfg.polyorder:
        return pos_m, rot
    h = w // 2
    out_pos, out_rot = apply_window_filter(pos_m, rot, smoothing_filter(PoseSmoothingConfig(w, cfg.polyorder)))
    for t in [*range(min(h, n)), *range(max(h, n - h), n)]:  # the ends: a window inside the episode
        out_pos[t], out_rot[t] = _local_fit(pos_m, rot, t, min(max(t - h, 0), n - w), w, cfg.polyorder)
    return out_pos, out_rot
