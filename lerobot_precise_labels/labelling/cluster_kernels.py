"""The largest DBSCAN cluster of a point cloud, compiled (numba), with Open3D's labels.

Why: Open3D's ``cluster_dbscan`` took 10-12 ms of a lift frame's 40 (1,900 voxel-downsampled
points, eps 1 cm, one thread; the colour and depth pass of all four views takes 2.6 ms): it
builds a KD-tree, stores every point's neighbour list and expands clusters through hash sets.
Only the largest cluster is needed, and a uniform grid of eps-sized cells finds every pair
within eps by looking at 27 cells.

Semantics are Open3D's ``PointCloud::ClusterDBSCAN`` (0.19), not an approximation of them:
a point is core when at least ``min_points`` points (itself included) lie closer than eps
(nanoflann's strict radius test); clusters
are the eps-connected components of core points, numbered in the order of their lowest core
index (Open3D's outer loop); a non-core point within eps of core points joins the cluster with
the lowest number among them (the first expansion that reaches it), or is noise. The largest
cluster is the first with the most points, as ``np.bincount(labels).argmax()`` picks it.
``tests/test_cluster_kernels.py`` compares the two on rendered frames and random clouds.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _lower_bound(sorted_keys, key):
    lo, hi = 0, sorted_keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _close(points, i, j, eps2):
    d2 = 0.0
    for k in range(3):
        t = points[i, k] - points[j, k]
        d2 += t * t
    return d2 < eps2


@njit(cache=True)
def _pairs_within(points, eps):
    """Every unordered pair closer than eps, each tested once.

    Points are sorted by their eps-sized cell; a pair can only lie in the same or adjacent cells,
    so each point looks forward only: later points of its own cell and of the cell after it
    in z (consecutive keys), the 3 cells of the next y row and the 9 of the next x slab, as
    five runs of sorted positions.
    """
    n = points.shape[0]
    lo = points[0].copy()
    for i in range(n):
        for k in range(3):
            lo[k] = min(lo[k], points[i, k])
    cells = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for k in range(3):
            cells[i, k] = np.int64(np.floor((points[i, k] - lo[k]) / eps)) + 1
    span = np.int64(3)
    for k in range(3):
        span = max(span, cells[:, k].max() + 2)
    keys = (cells[:, 0] * span + cells[:, 1]) * span + cells[:, 2]
    order = np.argsort(keys, kind="mergesort")
    sorted_keys = keys[order]
    eps2 = eps * eps
    pairs = np.empty((max(64, 16 * n), 2), dtype=np.int64)
    runs = np.empty((5, 2), dtype=np.int64)
    m = 0
    for s in range(n):
        i = order[s]
        key = sorted_keys[s]
        if s == 0 or key != sorted_keys[s - 1]:  # a new cell: its forward runs
            runs[0, 1] = _lower_bound(sorted_keys, key + 2)  # rest of this cell, and the next z
            r = 1
            for dx, dy in ((0, 1), (1, -1), (1, 0), (1, 1)):
                base = key + (dx * span + dy) * span
                runs[r, 0] = _lower_bound(sorted_keys, base - 1)
                runs[r, 1] = _lower_bound(sorted_keys, base + 2)
                r += 1
        runs[0, 0] = s + 1
        for r in range(5):
            for t in range(runs[r, 0], runs[r, 1]):
                j = order[t]
                if _close(points, i, j, eps2):
                    if m == pairs.shape[0]:
                        grown = np.empty((2 * m, 2), dtype=np.int64)
                        grown[:m] = pairs
                        pairs = grown
                    pairs[m, 0], pairs[m, 1] = i, j
                    m += 1
    return pairs[:m]


@njit(cache=True)
def _largest_cluster(points, eps, min_points):
    n = points.shape[0]
    pairs = _pairs_within(points, eps)
    count = np.ones(n, dtype=np.int64)  # itself
    for p in range(pairs.shape[0]):
        count[pairs[p, 0]] += 1
        count[pairs[p, 1]] += 1
    core = count >= min_points
    # union of core points within eps; each component's root is its lowest index
    parent = np.arange(n)
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        if core[i] and core[j]:
            ri, rj = _find(parent, i), _find(parent, j)
            if ri < rj:
                parent[rj] = ri
            elif rj < ri:
                parent[ri] = rj
    # cluster of each point: a core point's root (its component's lowest index, which orders
    # the clusters as Open3D numbers them); a border point's lowest neighbouring root; else -1
    root = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if core[i]:
            root[i] = _find(parent, i)
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        if core[i] == core[j]:
            continue
        border, other = (j, i) if core[i] else (i, j)
        if root[border] < 0 or root[other] < root[border]:
            root[border] = root[other]
    size = np.zeros(n, dtype=np.int64)
    for i in range(n):
        if root[i] >= 0:
            size[root[i]] += 1
    # roots increase with Open3D's cluster numbers: the first maximum is bincount-argmax's pick
    best_root, best_size = -1, 0
    for r in range(n):
        if size[r] > best_size:
            best_root, best_size = r, size[r]
    if best_root < 0:
        return np.zeros(n, dtype=np.bool_)
    return root == best_root


def largest_cluster_mask(points: np.ndarray, eps_m: float, min_points: int) -> np.ndarray:
    """Boolean mask (N,) of the largest DBSCAN cluster of ``points`` (N, 3); all False when every
    point is noise."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    return _largest_cluster(pts, float(eps_m), int(min_points))


@njit(cache=True)
def _voxel_centroids(points, voxel_m):
    n = points.shape[0]
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(n):
        for k in range(3):
            lo[k] = min(lo[k], points[i, k])
            hi[k] = max(hi[k], points[i, k])
    for k in range(3):
        lo[k] -= 0.5 * voxel_m
    span1 = np.int64(np.floor((hi[1] - lo[1]) / voxel_m)) + 1
    span2 = np.int64(np.floor((hi[2] - lo[2]) / voxel_m)) + 1
    # (voxel key, input index) in one integer: one plain sort orders the voxels and keeps each
    # voxel's points in input order (the order Open3D sums them in)
    packed = np.empty(n, dtype=np.int64)
    for i in range(n):
        c0 = np.int64(np.floor((points[i, 0] - lo[0]) / voxel_m))
        c1 = np.int64(np.floor((points[i, 1] - lo[1]) / voxel_m))
        c2 = np.int64(np.floor((points[i, 2] - lo[2]) / voxel_m))
        packed[i] = ((c0 * span1 + c1) * span2 + c2) * n + i
    packed.sort()
    out = np.empty((n, 3))
    m, count, previous = -1, 0, np.int64(-1)
    for s in range(n):
        key, i = packed[s] // n, packed[s] % n
        if key != previous:
            if m >= 0:
                for k in range(3):
                    out[m, k] /= count
            m += 1
            count = 0
            previous = key
            for k in range(3):
                out[m, k] = 0.0
        for k in range(3):
            out[m, k] += points[i, k]
        count += 1
    for k in range(3):
        out[m, k] /= count
    return out[: m + 1]


def voxel_centroids(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """The centroid of the points in each occupied voxel: Open3D's ``voxel_down_sample`` (0.19:
    voxels of ``voxel_m`` from the cloud's minimum bound less half a voxel, each point summed
    in input order, divided by the count), in voxel-key order instead of a hash map's.

    Why: Open3D's took 1.1 ms of a lift frame's ~13 (3,800 points, 37 frames, a loaded machine),
    this 0.3-0.37 ms, the same centroids (``tests/test_cluster_kernels.py``)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros((0, 3))
    cells = np.floor((pts.max(axis=0) - pts.min(axis=0)) / voxel_m) + 2
    if float(np.prod(cells)) * len(pts) >= 2.0**62:  # the packed sort key would overflow int64
        raise ValueError(f"voxel_centroids: {len(pts)} points over {cells.astype(int).tolist()} voxels of "
                         f"{voxel_m} m is too fine a grid")
    return _voxel_centroids(pts, float(voxel_m))
