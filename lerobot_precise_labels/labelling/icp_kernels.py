"""The tracker's inner loops, compiled (numba): nearest model samples, ICP normal equations, opening cost.

Why compiled: per tracked frame the articulated ICP asks ~11 times for the nearest sample of
each of ~2,000 points on three parts, and the opening search ~26 times for the finger points.
In numpy each ask is a dozen array passes; profiled on a square episode that was 75% of the
tracking time (``_nearest`` + grid queries 3.0 s of 7.9 s, the opening search 1.4 s, 120
frames). One pass per point does the same work (benchmarks/labeling.py reports frames/s).

Semantics are those of :class:`~lerobot_precise_labels.labelling.nearest_grid.NearestSampleGrid`
and the former numpy code, point by point: a cell is ``floor((p - origin) / cell)``, a point
outside the grid is at distance inf and maps to table entry 0, ties between parts go to the
first part (hand, finger 1, finger 2). Only the order of floating-point sums differs.

A grid is passed as the tuple ``(origin[3], cell_m, shape[3], table, samples[N, 3],
normals[N, 3])`` (:func:`grid_arrays`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def grid_arrays(grid, normals: np.ndarray) -> tuple:
    """A :class:`NearestSampleGrid` and its samples' normals as the kernels' tuple."""
    return (np.ascontiguousarray(grid.origin, dtype=np.float64), float(grid.cell_m),
            np.ascontiguousarray(grid.shape, dtype=np.int64), np.ascontiguousarray(grid.table, dtype=np.int32),
            grid.samples, np.ascontiguousarray(normals, dtype=np.float64))


@njit(cache=True, inline="always")
def _lookup(px, py, pz, grid):
    """(sample index, distance) of one point; outside the grid: (table[0], inf)."""
    origin, cell_m, shape, table, samples, _ = grid
    cx = math.floor((px - origin[0]) / cell_m)
    cy = math.floor((py - origin[1]) / cell_m)
    cz = math.floor((pz - origin[2]) / cell_m)
    if 0 <= cx < shape[0] and 0 <= cy < shape[1] and 0 <= cz < shape[2]:
        i = table[(cx * shape[1] + cy) * shape[2] + cz]
        dx, dy, dz = px - samples[i, 0], py - samples[i, 1], pz - samples[i, 2]
        return i, math.sqrt(dx * dx + dy * dy + dz * dz)
    return table[0], math.inf


@njit(cache=True)
def nearest_parts(points, shift, hand, finger1, finger2):
    """Nearest sample over hand and both fingers (finger 1 at +shift, finger 2 at -shift):
    (point, normal, distance, opening sign 0 / +1 / -1) per point."""
    n = points.shape[0]
    q = np.empty((n, 3))
    nrm = np.empty((n, 3))
    d = np.empty(n)
    sign = np.empty(n)
    for k in range(n):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        ih, dh = _lookup(px, py, pz, hand)
        i1, d1 = _lookup(px - shift[0], py - shift[1], pz - shift[2], finger1)
        i2, d2 = _lookup(px + shift[0], py + shift[1], pz + shift[2], finger2)
        if dh <= d1 and dh <= d2:
            s, i, grid, off = 0.0, ih, hand, 0.0
            d[k] = dh
        elif d1 <= d2:
            s, i, grid, off = 1.0, i1, finger1, 1.0
            d[k] = d1
        else:
            s, i, grid, off = -1.0, i2, finger2, -1.0
            d[k] = d2
        samples, normals = grid[4], grid[5]
        for c in range(3):
            q[k, c] = samples[i, c] + off * shift[c]
            nrm[k, c] = normals[i, c]
        sign[k] = s
    return q, nrm, d, sign


@njit(cache=True)
def normal_equations(x, q, nrm, d, sign, axis, max_correspondence_m, huber_m):
    """Gauss-Newton system of the articulated point-to-plane ICP over the correspondences within
    ``max_correspondence_m``: (J^T W J [7, 7], J^T W r [7], count). J's row per point:
    (x cross n, n, -sign/2 (n . axis)); W: Huber weights at scale ``huber_m``."""
    A = np.zeros((7, 7))
    g = np.zeros(7)
    j = np.empty(7)
    count = 0
    for k in range(x.shape[0]):
        if d[k] > max_correspondence_m:
            continue
        count += 1
        nx, ny, nz = nrm[k, 0], nrm[k, 1], nrm[k, 2]
        xx, xy, xz = x[k, 0], x[k, 1], x[k, 2]
        r = (xx - q[k, 0]) * nx + (xy - q[k, 1]) * ny + (xz - q[k, 2]) * nz
        j[0], j[1], j[2] = xy * nz - xz * ny, xz * nx - xx * nz, xx * ny - xy * nx
        j[3], j[4], j[5] = nx, ny, nz
        j[6] = -0.5 * sign[k] * (nx * axis[0] + ny * axis[1] + nz * axis[2])
        w = 1.0 / max(1.0, abs(r) / huber_m)
        for a in range(7):
            wa = w * j[a]
            g[a] += wa * r
            for b in range(a + 1):
                A[a, b] += wa * j[b]
    for a in range(7):
        for b in range(a):
            A[b, a] = A[a, b]
    return A, g, count


@njit(cache=True)
def opening_cost(points, shift, finger1, finger2, truncation_m):
    """Mean over points of the distance to the nearer finger (finger 1 at +shift, 2 at -shift),
    each distance truncated at ``truncation_m`` (nan for no points, as numpy's mean)."""
    if points.shape[0] == 0:
        return np.nan
    total = 0.0
    for k in range(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        d1 = _lookup(px - shift[0], py - shift[1], pz - shift[2], finger1)[1]
        d2 = _lookup(px + shift[0], py + shift[1], pz + shift[2], finger2)[1]
        total += min(min(d1, d2), truncation_m)
    return total / points.shape[0]
