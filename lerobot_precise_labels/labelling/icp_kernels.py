"""The tracker's inner loops, compiled (numba): nearest model samples, ICP normal equations, opening cost.

Why compiled: per tracked frame the articulated ICP asks ~11 times for the nearest sample of
each of ~2,000 points on three parts, and the opening search ~26 times for the finger points.
In numpy each ask is a dozen array passes, and these asks are most of the tracking time; one
compiled pass per point does the same work (benchmarks/labeling.py reports frames/s; the
profiles and timings behind this module's choices: docs/results/2026-12-16-labeling_speed.md
and docs/results/2026-12-17-labeling_speed.md).

Semantics are those of :class:`~lerobot_precise_labels.labelling.nearest_grid.NearestSampleGrid`
and the former numpy code, point by point: a cell is ``floor((p - origin) / cell)``, a point
outside the grid is at distance inf and maps to table entry 0, ties between parts go to the
first part (hand, finger 1, finger 2). Only the order of floating-point sums differs.

The three parts' grids are passed as one tuple (:func:`part_arrays`): ``(origins[P, 3],
cells_m[P], shapes[P, 3], table_offsets[P], tables, samples[N, 3], normals[N, 3])``, the parts'
tables and samples concatenated (table entries index the concatenated samples). Why one tuple
of flat arrays and a scalar cell helper: numba pays a reference-count round trip per array
each time a tuple of arrays is unpacked, which costs several times the look-up itself, so the
arrays are unpacked once per call, not once per point.

:func:`nearest_parts` and :func:`opening_cost` share one loop (``_nearest_scan``) that is told
which parts to scan and whether to write per-point results, so the two cannot drift apart; the
choice of the nearer part is a select, not a branch, because which finger is nearer is a coin
flip per point and a branch on it is mispredicted half the time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# per part (hand, finger 1, finger 2): the finger's shift is applied with this sign
PART_SIGNS = (0.0, 1.0, -1.0)


def part_arrays(grids, normals) -> tuple:
    """:class:`NearestSampleGrid` s of hand, finger 1 and finger 2 and their samples' normals as
    the kernels' tuple of concatenated arrays."""
    sample_offsets = np.cumsum([0] + [len(g.samples) for g in grids[:-1]])
    table_offsets = np.cumsum([0] + [len(g.table) for g in grids[:-1]]).astype(np.int64)
    tables = np.concatenate([g.table.astype(np.int64) + o for g, o in zip(grids, sample_offsets, strict=True)])
    return (np.ascontiguousarray([g.origin for g in grids], dtype=np.float64),
            np.array([g.cell_m for g in grids], dtype=np.float64),
            np.ascontiguousarray([g.shape for g in grids], dtype=np.int64), table_offsets,
            # int16 when the samples allow (18,410 for the Panda model at 2 mm): half the memory
            # of the hand's 2.2 M-cell table, fewer cache misses per look-up
            tables.astype(np.int16 if len(tables) and tables.max() < 2**15 else np.int32), np.ascontiguousarray(np.concatenate([g.samples for g in grids]), dtype=np.float64),
            np.ascontiguousarray(np.concatenate(normals), dtype=np.float64))


@njit(cache=True)
def _cell_index(px, py, pz, o0, o1, o2, cell_m, n0, n1, n2):
    """Flat index of a point's cell in one part's table, or -1 outside the grid."""
    cx = math.floor((px - o0) / cell_m)
    cy = math.floor((py - o1) / cell_m)
    cz = math.floor((pz - o2) / cell_m)
    if 0 <= cx < n0 and 0 <= cy < n1 and 0 <= cz < n2:
        return (cx * n1 + cy) * n2 + cz
    return -1


@njit(cache=True)
def _nearest_scan(points, shift, parts, first_part, truncation_m, q, nrm, d, sign):
    """The one look-up loop of :func:`nearest_parts` and :func:`opening_cost`: per point the
    nearest sample over parts ``first_part``..2 (finger 1 at +shift, finger 2 at -shift).
    With ``q`` of one row per point it writes (sample, normal, distance, opening sign) there;
    with empty arrays it writes nothing. Returns the sum over points of the nearest distance
    truncated at ``truncation_m``. Outside every part's grid a point is at distance inf and
    takes entry 0 of the first part's table; ties go to the earlier part."""
    origins, cells, shapes, offsets, tables, samples, normals = parts
    write = q.shape[0] > 0
    total = 0.0
    for k in range(points.shape[0]):
        best_i, best_d, best_p = -1, math.inf, first_part
        for p in range(first_part, 3):
            s = PART_SIGNS[p]
            px, py, pz = points[k, 0] - s * shift[0], points[k, 1] - s * shift[1], points[k, 2] - s * shift[2]
            c = _cell_index(px, py, pz, origins[p, 0], origins[p, 1], origins[p, 2], cells[p], shapes[p, 0],
                            shapes[p, 1], shapes[p, 2])
            if c >= 0:
                i = tables[offsets[p] + c]
                dx, dy, dz = px - samples[i, 0], py - samples[i, 1], pz - samples[i, 2]
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                if write:
                    # selects, not a branch: which part is nearer is a coin flip per point
                    better = dist < best_d
                    best_i = i if better else best_i
                    best_p = p if better else best_p
                    best_d = dist if better else best_d
                else:
                    best_d = min(best_d, dist)
        if write:
            if best_i < 0:
                best_i = tables[offsets[first_part]]
            off = PART_SIGNS[best_p]
            for c in range(3):
                q[k, c] = samples[best_i, c] + off * shift[c]
                nrm[k, c] = normals[best_i, c]
            d[k] = best_d
            sign[k] = off
        total += min(best_d, truncation_m)
    return total


@njit(cache=True)
def nearest_parts(points, shift, parts):
    """Nearest sample over hand and both fingers (finger 1 at +shift, finger 2 at -shift):
    (point, normal, distance, opening sign 0 / +1 / -1) per point. Outside a part's grid its
    distance is inf and its sample is table entry 0; ties go to the earlier part."""
    n = points.shape[0]
    q, nrm, d, sign = np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n)
    _nearest_scan(points, shift, parts, 0, math.inf, q, nrm, d, sign)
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
def opening_cost(points, shift, parts, truncation_m):
    """Mean over points of the distance to the nearer finger (finger 1 at +shift, 2 at -shift),
    each distance truncated at ``truncation_m`` (nan for no points, as numpy's mean)."""
    if points.shape[0] == 0:
        return np.nan
    none3, none1 = np.empty((0, 3)), np.empty(0)
    return _nearest_scan(points, shift, parts, 1, truncation_m, none3, none3, none1, none1) / points.shape[0]


@njit(cache=True)
def small_motion(step):
    """4x4 rigid motion from a (rotation vector, translation) Gauss-Newton step (Rodrigues)."""
    wx, wy, wz = step[0], step[1], step[2]
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    K = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
    R = np.eye(3)
    if angle < 1e-12:
        R += K
    else:
        K /= angle
        R += math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = step[3:6]
    return out


@njit(cache=True)
def _transform(points, T):
    out = np.empty_like(points)
    for k in range(points.shape[0]):
        for c in range(3):
            out[k, c] = T[c, 0] * points[k, 0] + T[c, 1] * points[k, 1] + T[c, 2] * points[k, 2] + T[c, 3]
    return out


@njit(cache=True)
def articulated_icp(points, tool_from_world, opening_m, axis, parts, criteria):
    """Gauss-Newton iterations of the articulated point-to-plane ICP (GripperTracker._icp):
    (tool_from_world, opening, iterations run). One compiled loop: per iteration the Python
    version spent about as long in its own numpy calls (transform, solve, Rodrigues) as in the
    look-ups. ``criteria``: ``IcpCriteria.kernel_criteria(max_opening_m)``, a tuple (max_iterations,
    max_correspondence_m, huber_m, min_correspondences, opening_damping, converged_rotation_rad,
    converged_translation_m, converged_opening_m, max_opening_m, over_relaxation,
    over_relaxation_min_cosine, over_relaxation_min_ratio).

    Over-relaxation: a step that points the way the previous one did (cosine above the minimum)
    and is not much shorter (length ratio above the minimum) is a slow, linear approach, which
    the Huber weights cause when most residuals lie past the Huber scale (depth noise): the step
    is then scaled by ``over_relaxation``. A fast (superlinear) approach, as on clean depth, has
    short ratios and is left alone. The convergence test reads the unscaled step."""
    (max_iterations, max_correspondence_m, huber_m, min_correspondences, opening_damping, converged_rotation_rad,
     converged_translation_m, converged_opening_m, max_opening_m, relax, relax_min_cosine, relax_min_ratio) = criteria
    T = tool_from_world.copy()
    opening = opening_m
    previous = np.zeros(7)
    iterations = 0
    for _ in range(max_iterations):
        iterations += 1
        x = _transform(points, T)
        q, n, d, sign = nearest_parts(x, 0.5 * opening * axis, parts)
        A, g, count = normal_equations(x, q, n, d, sign, axis, max_correspondence_m, huber_m)
        if count < min_correspondences:
            break
        A[6, 6] += opening_damping
        step = np.linalg.solve(A, -g)
        converged = (math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) < converged_rotation_rad
                     and math.sqrt(step[3] ** 2 + step[4] ** 2 + step[5] ** 2) < converged_translation_m)
        raw = step.copy()
        if relax != 1.0 and iterations > 1 and not converged:
            norms = math.sqrt(np.dot(step, step) * np.dot(previous, previous))
            if (norms > 0.0 and np.dot(step, previous) > relax_min_cosine * norms
                    and np.dot(step, step) > relax_min_ratio ** 2 * np.dot(previous, previous)):
                step = step * relax
        previous = raw
        T = small_motion(step) @ T
        # the opening's test is on the change applied, not the step: at a bound (a fully open
        # gripper under depth noise) the step keeps pushing outward and is clipped, and a test
        # on it never passed (83% of structured_light ICP calls ran all 30 iterations)
        clipped = min(max(opening + step[6], 0.0), max_opening_m)
        opening_change = abs(clipped - opening)
        opening = clipped
        if converged and opening_change < converged_opening_m:
            break
    return T, opening, iterations
