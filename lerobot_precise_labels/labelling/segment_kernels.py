"""One camera's tool points in one compiled pass (numba): colour test, depth range, back-projection.

Why compiled: per frame every camera's 256 x 256 view was a dozen numpy passes (channel max and
min, a saturation/value pre-test, HSV of the candidates, the hue test, the depth range,
``nonzero``, back-projection): about 1.4 ms per view, 4 views a frame, a third of the tracking
time of a square episode. One pass over the pixels does the same work and allocates once.
Two passes since 2026-12-17: a branch-free pre-test over every pixel (it vectorises), then the
float work on the 4-8% that pass it; the branchy single pass spent most of its time on
mispredicted branches (same points; 400 -> 308 us a lift view, best of 30 rounds over 40 views
in one process, both versions, a loaded machine).

Semantics are those of :meth:`~lerobot_precise_labels.tool_colour.HsvColourRange.contains` and
:func:`~lerobot_precise_labels.camera_geometry.backproject_depth`, pixel by pixel: HSV in
float32 as ``rgb_to_hsv`` computes it, thresholds compared in float32 as NumPy compares a
float32 array with a Python float, the depth tests in the depth map's own dtype, points in
row-major pixel order (``nonzero``'s). Only the order of the back-projection's floating-point
sums may differ (``tests/test_segment_kernels.py`` compares both ways on rendered views).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _candidates(rgb, cand_min_value, cand_min_sat):
    """Per pixel, whether it passes the integer pre-test of HsvColourRange.contains (bright and
    saturated enough; a superset of the float thresholds), as a flat uint8 mask. Without a
    branch, so the loop vectorises."""
    h, w, _ = rgb.shape
    flat = rgb.reshape(h * w * 3)
    mask = np.empty(h * w, dtype=np.uint8)
    for i in range(h * w):
        r, g, b = np.int32(flat[3 * i]), np.int32(flat[3 * i + 1]), np.int32(flat[3 * i + 2])
        cmax, cmin = max(r, max(g, b)), min(r, min(g, b))
        mask[i] = (cmax >= cand_min_value) & (np.float64(cmax - cmin + 1) >= cand_min_sat * np.float64(cmax))
    return mask


@njit(cache=True)
def _tool_points(rgb, depth, K, cam_to_world, hue_centre, hue_tol, min_sat32, min_val32, cand_min_value,
                 cand_min_sat, depth_min, depth_max):
    h, w = depth.shape
    candidate = _candidates(rgb, cand_min_value, cand_min_sat)
    out = np.empty((h * w, 3), dtype=np.float64)
    n = 0
    f255, f60, f180, f360 = np.float32(255.0), np.float32(60.0), np.float32(180.0), np.float32(360.0)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    for i in range(h * w):
        if not candidate[i]:
            continue
        v = i // w
        u = i - v * w
        z = depth[v, u]
        if not (z > depth_min and z < depth_max and np.isfinite(z) and z > 0):
            continue
        rf, gf, bf = np.float32(rgb[v, u, 0]) / f255, np.float32(rgb[v, u, 1]) / f255, np.float32(rgb[v, u, 2]) / f255
        cmax = max(rf, gf, bf)
        delta = cmax - min(rf, gf, bf)
        if delta > 0:
            if cmax == rf:
                hue = (gf - bf) / delta
                if hue < 0:  # the modulo only where it changes the value (it costs ~20 ns)
                    hue = hue % np.float32(6.0)
            elif cmax == gf:
                hue = (bf - rf) / delta + np.float32(2.0)
            else:
                hue = (rf - gf) / delta + np.float32(4.0)
            hue_deg = hue * f60
        else:
            hue_deg = np.float32(0.0)
        sat = delta / cmax if cmax > 0 else np.float32(0.0)
        dh = hue_deg - hue_centre + f180
        if dh < 0 or dh >= f360:
            dh = dh % f360
        dh = abs(dh - f180)
        if not (dh <= hue_tol and sat >= min_sat32 and cmax >= min_val32):
            continue
        zf = np.float64(z)
        x = (u - cx) * zf / fx
        y = (v - cy) * zf / fy
        for k in range(3):
            out[n, k] = (x * cam_to_world[k, 0] + y * cam_to_world[k, 1] + zf * cam_to_world[k, 2]
                         + cam_to_world[k, 3])
        n += 1
    return out[:n]


def tool_points_compiled(rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray, camera_to_world: np.ndarray,
                         colour, depth_range_m: tuple[float, float]) -> np.ndarray:
    """World points (N, 3) of the pixels in ``colour`` (an ``HsvColourRange``) with depth inside
    ``depth_range_m`` (open interval), in row-major pixel order."""
    depth = np.ascontiguousarray(depth_m)
    if depth.dtype not in (np.float32, np.float64):
        depth = depth.astype(np.float64)
    as_depth = depth.dtype.type
    return _tool_points(
        np.ascontiguousarray(rgb, dtype=np.uint8), depth, np.ascontiguousarray(K, dtype=np.float64),
        np.ascontiguousarray(camera_to_world, dtype=np.float64), np.float32(colour.hue_centre_deg),
        np.float32(colour.hue_tolerance_deg), np.float32(colour.min_saturation), np.float32(colour.min_value),
        int(colour.min_value * 255.0) - 1, float(colour.min_saturation),
        as_depth(depth_range_m[0]), as_depth(depth_range_m[1]),
    )
