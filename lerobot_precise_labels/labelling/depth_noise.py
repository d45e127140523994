"""A depth-sensor noise model, applied to clean simulated depth to test the labeller's robustness.

Structured-light / stereo RGB-D cameras show (1) noise growing with range, roughly with the
square of the depth; (2) dropped pixels (no return: depth 0); (3) flying pixels at depth
discontinuities, whose depth lies between the foreground and the background. Defaults give
about 1 mm standard deviation at 1 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter


@dataclass
class DepthNoiseConfig:
    enabled: bool = False
    sigma_at_1m_m: float = 0.001  # std of the Gaussian noise at 1 m; grows with depth squared
    drop_probability: float = 0.01  # pixels with no depth
    flying_probability: float = 0.5  # share of edge pixels given an in-between depth
    edge_jump_m: float = 0.02  # a 3x3 depth range above this marks a discontinuity
    seed: int = 0


def add_depth_noise(depth_m: np.ndarray, cfg: DepthNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    d = np.asarray(depth_m, dtype=np.float32)
    near, far = minimum_filter(d, size=3), maximum_filter(d, size=3)
    edge = (far - near) > cfg.edge_jump_m
    noisy = d + rng.standard_normal(d.shape).astype(np.float32) * (cfg.sigma_at_1m_m * d * d)
    flying = edge & (rng.random(d.shape) < cfg.flying_probability)
    mix = rng.random(d.shape).astype(np.float32)
    noisy = np.where(flying, near + mix * (far - near), noisy)
    noisy[rng.random(d.shape) < cfg.drop_probability] = 0.0
    return noisy
