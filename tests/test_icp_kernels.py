"""The compiled tracker loops (labelling/icp_kernels.py) against the numpy formulation they
replace, on the real gripper model: same nearest samples, same normal equations, same cost."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_precise_labels.labelling import icp_kernels
from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
from lerobot_precise_labels.labelling.tracker import GripperTracker


@pytest.fixture(scope="module")
def tracker():
    return GripperTracker(panda_gripper_model(0.002))


def _points(tracker, opening_m, n=3000, seed=0):
    """Model points at an opening, jittered by up to 5 mm, plus some far outside every grid."""
    rng = np.random.default_rng(seed)
    pts, _ = tracker.model.points(opening_m)
    pts = pts[rng.choice(len(pts), n)] + rng.normal(0, 0.002, (n, 3))
    pts[: n // 20] += 0.5  # outside
    return np.ascontiguousarray(pts)


def _numpy_nearest(tracker, points, opening_m):
    hand, f1, f2 = tracker._grids
    m = tracker.model
    shift = 0.5 * opening_m * m.finger1_axis
    ih, dh, _ = hand.query(points)
    i1, d1, _ = f1.query(points - shift)
    i2, d2, _ = f2.query(points + shift)
    part = np.argmin(np.stack([dh, d1, d2]), axis=0)
    q = np.where((part == 0)[:, None], hand.samples[ih],
                 np.where((part == 1)[:, None], f1.samples[i1] + shift, f2.samples[i2] - shift))
    n = np.where((part == 0)[:, None], m.hand_normals[ih],
                 np.where((part == 1)[:, None], m.finger1_normals[i1], m.finger2_normals[i2]))
    return q, n, np.choose(part, [dh, d1, d2]), np.choose(part, [0.0, 1.0, -1.0])


@pytest.mark.parametrize("opening_m", [0.0, 0.031, 0.08])
def test_nearest_parts_equals_the_grid_lookup(tracker, opening_m):
    pts = _points(tracker, opening_m)
    q, n, d, sign = tracker._nearest(pts, opening_m)
    rq, rn, rd, rsign = _numpy_nearest(tracker, pts, opening_m)
    inside = np.isfinite(rd)
    assert 0.8 < inside.mean() < 1.0  # both kinds of points are exercised
    np.testing.assert_array_equal(sign, rsign)
    np.testing.assert_array_equal(d, rd)
    np.testing.assert_array_equal(q, rq)
    np.testing.assert_array_equal(n, rn)
    assert set(np.unique(sign)) == {0.0, 1.0, -1.0}


def test_normal_equations_equal_the_numpy_construction(tracker):
    opening = 0.03
    pts = _points(tracker, opening, seed=1)
    q, n, d, sign = tracker._nearest(pts, opening)
    max_corr, huber = 0.008, 0.0005
    A, g, count = icp_kernels.normal_equations(pts, q, n, d, sign, tracker._axis, max_corr, huber)
    ok = d <= max_corr
    xo, no = pts[ok], n[ok]
    r = np.einsum("ij,ij->i", xo - q[ok], no)
    J = np.concatenate([np.cross(xo, no), no, (-0.5 * sign[ok] * (no @ tracker._axis))[:, None]], axis=1)
    w = 1.0 / np.maximum(1.0, np.abs(r) / huber)
    assert count == ok.sum() > 1000
    np.testing.assert_allclose(A, (J * w[:, None]).T @ J, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(g, (J * w[:, None]).T @ r, rtol=1e-10, atol=1e-14)


def test_opening_cost_is_lowest_at_the_true_opening(tracker):
    truth = 0.05
    pts, _ = tracker.model.points(truth)
    fingers = np.ascontiguousarray(pts[pts[:, 2] > tracker.model.finger_region_min_z])
    costs = {w: icp_kernels.opening_cost(fingers, 0.5 * w * tracker._axis, tracker._kernel_parts, 0.005)
             for w in (0.03, 0.045, truth, 0.055, 0.07)}
    # at the truth what is left is the look-up's cell-centre approximation (nearest_grid.py):
    # measured 1.5 mm mean with 2 mm samples and 1 mm cells; 20 mm off, 3.7 mm
    assert min(costs, key=costs.get) == truth and costs[truth] < 0.002
    assert costs[0.03] > 2 * costs[truth]
    assert np.isnan(icp_kernels.opening_cost(np.zeros((0, 3)), np.zeros(3), tracker._kernel_parts, 0.005))


def _python_icp(tracker, pts, T, opening, cfg=None):
    """The articulated ICP's iterations in numpy, as the tracker ran them before they were
    compiled, with the over-relaxation of aligned, slowly shrinking steps (IcpCriteria)."""
    cfg = cfg or tracker.cfg.icp
    previous, iterations = np.zeros(7), 0
    for _ in range(cfg.max_iterations):
        iterations += 1
        x = pts @ T[:3, :3].T + T[:3, 3]
        q, n, d, sign = tracker._nearest(x, opening)
        A, g, count = icp_kernels.normal_equations(x, q, n, d, sign, tracker._axis, cfg.max_correspondence_m,
                                                   cfg.huber_m)
        if count < cfg.min_correspondences:
            break
        A[6, 6] += cfg.opening_damping
        step = np.linalg.solve(A, -g)
        converged = (np.linalg.norm(step[:3]) < cfg.converged_rotation_rad
                     and np.linalg.norm(step[3:6]) < cfg.converged_translation_m)
        raw = step.copy()
        if iterations > 1 and not converged and np.linalg.norm(previous) > 0:
            cosine = step @ previous / (np.linalg.norm(step) * np.linalg.norm(previous))
            ratio = np.linalg.norm(step) / np.linalg.norm(previous)
            if cosine > cfg.over_relaxation_min_cosine and ratio > cfg.over_relaxation_min_ratio:
                step = step * cfg.over_relaxation
        previous = raw
        w = step[:3]
        angle = np.linalg.norm(w)
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / angle
        M = np.eye(4)
        M[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        M[:3, 3] = step[3:6]
        T = M @ T
        clipped = float(np.clip(opening + step[6], 0.0, 0.08))
        change, opening = abs(clipped - opening), clipped
        if converged and change < cfg.converged_opening_m:
            break
    return T, opening, iterations


@pytest.mark.parametrize("relaxed", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_compiled_icp_iterations_equal_the_python_loop(tracker, seed, relaxed):
    """From a pose 1 cm / 3 deg off and an opening 6 mm off, on jittered model points; with the
    over-relaxation (the default) and without it."""
    from lerobot_precise_labels.labelling.tracker import IcpCriteria, small_motion

    rng = np.random.default_rng(seed)
    truth = 0.04
    pts = _points(tracker, truth, n=1500, seed=seed)[100:]  # drop the far-outside points
    T0 = small_motion(np.r_[rng.normal(0, 0.03, 3), rng.normal(0, 0.006, 3)])
    cfg = tracker.cfg.icp if relaxed else IcpCriteria(over_relaxation=1.0)
    T, opening, iterations = icp_kernels.articulated_icp(pts, T0, truth + 0.006, tracker._axis, tracker._kernel_parts,
                                                         cfg.kernel_criteria(0.08))
    rT, ropening, riterations = _python_icp(tracker, pts, T0, truth + 0.006, cfg)
    np.testing.assert_allclose(T, rT, rtol=0, atol=1e-9)
    assert abs(opening - ropening) < 1e-9 and iterations == riterations
    assert np.linalg.norm(T[:3, 3]) < 0.002 and abs(opening - truth) < 0.002  # it did converge near the truth


def test_over_relaxation_shortens_a_noisy_approach_to_the_same_fit(tracker):
    """Points with 2 mm of depth-like noise along the normals (4x the Huber scale: the slow, linear
    regime), from poses 5 mm / 2 deg off, six draws: the relaxed loop needs fewer iterations in
    all and ends where the unrelaxed one does, up to how flat the noisy optimum is (measured: 84
    against 108 iterations, fits at most 0.18 mm and openings 0.38 mm apart; the loops stop at
    steps of 30 um, not at the optimum)."""
    from lerobot_precise_labels.labelling.tracker import IcpCriteria, small_motion

    plain = IcpCriteria(over_relaxation=1.0)
    used = {"relaxed": 0, "plain": 0}
    for seed in range(6):
        rng = np.random.default_rng(seed)
        pts, normals = tracker.model.points(0.04)
        pick = rng.choice(len(pts), 2000, replace=False)
        pts = np.ascontiguousarray(pts[pick] + normals[pick] * rng.normal(0, 0.002, (2000, 1)))
        T0 = small_motion(np.r_[np.deg2rad(2.0) * rng.normal(size=3) / np.sqrt(3), 0.005 * rng.normal(size=3) / np.sqrt(3)])
        T_r, o_r, it_r = icp_kernels.articulated_icp(pts, T0, 0.04, tracker._axis, tracker._kernel_parts,
                                                     tracker.cfg.icp.kernel_criteria(0.08))
        T_p, o_p, it_p = icp_kernels.articulated_icp(pts, T0, 0.04, tracker._axis, tracker._kernel_parts,
                                                     plain.kernel_criteria(0.08))
        used["relaxed"] += it_r
        used["plain"] += it_p
        assert np.linalg.norm(T_r[:3, 3] - T_p[:3, 3]) < 5e-4 and abs(o_r - o_p) < 6e-4, seed
    assert used["relaxed"] < 0.85 * used["plain"], used


def test_icp_stops_when_the_opening_sits_at_its_bound(tracker):
    """A gripper fully open (0.08 m) with points that pull it wider: the step is clipped every
    iteration, and the loop must stop once the pose has converged, not run to the cap."""
    pts, _ = tracker.model.points(0.08)
    pts = np.ascontiguousarray(pts[::3])
    # the finger points 1.5 mm further out than the widest model: the opening wants > 0.08
    finger = pts[:, 2] > tracker.model.finger_region_min_z
    pts[finger] += 0.0015 * np.sign(pts[finger] @ tracker._axis)[:, None] * tracker._axis
    cfg = tracker.cfg.icp
    def run(iterations):
        criteria = (iterations, *cfg.kernel_criteria(0.08)[1:])
        return icp_kernels.articulated_icp(pts, np.eye(4), 0.08, tracker._axis, tracker._kernel_parts, criteria)
    T_cap, opening_cap, used = run(cfg.max_iterations)
    assert opening_cap == 0.08 and used < cfg.max_iterations // 3
    # the result is reached well before the cap: the same pose and opening with a third of it
    T_few, opening_few, _ = run(cfg.max_iterations // 3)
    np.testing.assert_array_equal(T_cap, T_few)
    assert opening_few == opening_cap
