"""The real-rig model (sim/rig_model.py): each error is there, with its stated size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from lerobot_precise_labels.labelling.episode import LabellerConfig
from lerobot_precise_labels.sim.rig_model import (
    SENSOR_PRESETS,
    CalibrationErrorConfig,
    DepthSensorModel,
    RigDegrader,
    RigModelConfig,
    degrade_depth,
    distort_image,
)

K = np.array([[200.0, 0, 127.5], [0, 200.0, 127.5], [0, 0, 1]])


@dataclass
class _View:
    rgb: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    camera_to_world: np.ndarray


def _plane(z=1.0, n=256):
    return np.full((n, n), z)


def test_axial_noise_has_the_presets_std_and_a_correlated_part():
    rng = np.random.default_rng(0)
    for name in ("structured_light", "stereo", "tof"):
        s = SENSOR_PRESETS[name]
        flat = DepthSensorModel(**{**s.__dict__, "scale_bias_std": 0.0, "dropout_probability": 0.0,
                                   "quantisation_at_1m_m": 0.0})
        d = degrade_depth(_plane(), flat, 0.0, rng)
        sigma = float(flat.axial_sigma_m(1.0))
        assert abs(d.std() / sigma - 1) < 0.1, (name, d.std(), sigma)
        # the correlated part does not average out: the mean of a 16x16 patch varies far more
        # than sigma / 16, which is what white noise would give
        patches = (d - 1.0)[:256, :256].reshape(16, 16, 16, 16).mean(axis=(1, 3))
        white = sigma / 16
        expected = sigma * np.sqrt(flat.correlated_share)  # patch << correlation area: ~unchanged
        assert patches.std() > 2.5 * white, (name, patches.std(), white)
        assert patches.std() < 1.2 * expected + white
    white = SENSOR_PRESETS["white"]
    d = degrade_depth(_plane(), DepthSensorModel(sigma_quadratic_per_m=0.001), 0.0, rng)
    patches = (d - 1.0).reshape(16, 16, 16, 16).mean(axis=(1, 3))
    assert patches.std() < 1.5 * 0.001 / 16  # the white model averages out
    assert white.correlated_share == 0.0


def test_range_growth_quantisation_dropouts_and_flying_pixels():
    rng = np.random.default_rng(1)
    s = SENSOR_PRESETS["structured_light"]
    assert s.axial_sigma_m(2.0) > 3 * s.axial_sigma_m(1.0)  # quadratic in range
    q = DepthSensorModel(quantisation_at_1m_m=0.001)
    d = degrade_depth(_plane(1.23456), q, 0.0, rng)
    assert np.allclose(d, 1.235, atol=1e-6)
    drop = degrade_depth(_plane(), DepthSensorModel(dropout_probability=0.05), 0.0, rng)
    assert 0.04 < np.mean(drop == 0) < 0.06
    step = _plane()
    step[:, 128:] = 1.5  # a depth edge down the middle
    fly = degrade_depth(step, DepthSensorModel(flying_probability=1.0), 0.0, rng)
    between = (fly > 1.001) & (fly < 1.499)
    assert between.any() and set(np.unique(np.nonzero(between)[1])) <= {127, 128}
    assert np.all(degrade_depth(np.zeros((8, 8)), s, 0.0, rng) == 0)  # no depth stays no depth


def test_per_camera_scale_bias_and_calibration_error_are_fixed_per_camera():
    cfg = RigModelConfig(sensor="structured_light", seed=3,
                         calibration_error=CalibrationErrorConfig(translation_m=0.0015, rotation_deg=0.15,
                                                                  focal_scale=0.002, principal_point_px=0.5))
    deg = RigDegrader(cfg)
    T = np.eye(4)
    T[:3, 3] = [1.0, 0.0, 1.5]
    views = [_View(np.zeros((64, 64, 3), np.uint8), _plane(1.0, 64), K, T) for _ in range(3)]
    first, second = deg(views), deg(views)
    for a, b, _v in zip(first, second, views, strict=False):
        assert np.allclose(a.camera_to_world, b.camera_to_world) and np.allclose(a.K, b.K)  # fixed
        assert np.linalg.norm(a.camera_to_world[:3, 3] - T[:3, 3]) == pytest.approx(0.0015, rel=1e-9)
        dR = a.camera_to_world[:3, :3] @ T[:3, :3].T
        angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        assert angle == pytest.approx(0.15, rel=1e-6)
        assert abs(a.K[0, 0] / K[0, 0] - 1) == pytest.approx(0.002)
        assert np.hypot(a.K[0, 2] - K[0, 2], a.K[1, 2] - K[1, 2]) == pytest.approx(0.5)
    # each camera its own error and depth scale
    assert not np.allclose(first[0].camera_to_world, first[1].camera_to_world)
    scales = [deg.camera_errors(i, K, T)[0] for i in range(3)]
    assert len(set(scales)) == 3 and max(abs(x) for x in scales) < 5 * SENSOR_PRESETS["structured_light"].scale_bias_std
    # a clean rig model changes nothing
    assert RigDegrader(RigModelConfig())(views) is views


def test_distortion_moves_off_centre_pixels_only():
    img = np.zeros((65, 65), np.float32)
    img[32, 32], img[32, 60] = 1.0, 2.0
    K65 = np.array([[60.0, 0, 32], [0, 60.0, 32], [0, 0, 1]])
    assert np.array_equal(distort_image(img, K65, 0.0), img)
    d = distort_image(img, K65, 0.2)  # the centre stays, a point near the edge moves
    assert d[32, 32] == 1.0
    assert d[32, 60] != 2.0 and (d == 2.0).any()


def test_bad_rig_model_is_refused_and_round_trips():
    with pytest.raises(KeyError, match="unknown sensor preset 'kinect9'"):
        RigModelConfig(sensor="kinect9")
    with pytest.raises(ValueError, match="translation_m must be >= 0"):
        CalibrationErrorConfig(translation_m=-1.0)
    with pytest.raises(ValueError, match="correlated_share must be in"):
        DepthSensorModel(correlated_share=1.5)
    rig = RigModelConfig(sensor="tof", calibration_error=CalibrationErrorConfig(rotation_deg=0.1))
    assert RigModelConfig(**rig.to_record()) == rig
    # the simulated rig is not a labeller setting: records of datasets labelled when it was one
    # (as "rig", or before that as "depth_noise") read back to the labeller they were made with
    cfg = LabellerConfig()
    for old_key, old_value in (("rig", rig.to_record()), ("depth_noise", {"enabled": True, "seed": 4})):
        old = {**cfg.to_record(), old_key: old_value}
        assert LabellerConfig.from_record(old) == cfg, old_key
    assert not hasattr(cfg, "rig")
