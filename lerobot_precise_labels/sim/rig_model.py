"""What a real RGB-D rig does to clean simulated views: a depth-sensor model and calibration error.

Used by the benchmarks and the tests to label simulated episodes as a real rig would see them:
``label_dataset(cfg, sensor=RigModelConfig(...))`` or ``RigModelConfig(...).degrader(episode)``
applied to an episode's views before ``label_episode``. It is simulation's business, so the
labeller's own config (what a real rig's user sets) does not carry it. Clean depth is exact and the stored calibration is the true one; a
real rig differs in two ways, both modelled here:

1. **the sensor** (:class:`DepthSensorModel`, presets in :data:`SENSOR_PRESETS`): axial noise
   growing with range, part of it spatially correlated (block matching and structured-light
   correlation windows smear one error over neighbouring pixels, so it does *not* average out
   over a cluster of points the way white noise does); a per-camera depth-scale bias, fixed
   for a recording; quantisation; dropouts, random and at depth edges; flying pixels on depth
   edges;
2. **the calibration** (:class:`CalibrationErrorConfig`): the stored camera-to-world and
   intrinsics differ from the true ones by a fixed error per camera (a good checkerboard
   calibration is ~1.5 mm / 0.15 deg per camera); optionally radial lens distortion left in
   the images while the stored intrinsics are pinhole (a rig whose images were not undistorted).

Sources of the preset parameters (docs/real_rig.md has the table, in its simulated-rig section):
- ``structured_light`` (Kinect v1 class): axial std 1.2 mm + 1.9 mm/m^2 (z - 0.4 m)^2, from
  Nguyen, Izadi & Lovell, "Modeling Kinect Sensor Noise for Improved 3D Reconstruction and
  Tracking" (3DIMPVT 2012); quadratic growth and disparity quantisation from Khoshelham &
  Elberink, "Accuracy and Resolution of Kinect Depth Data" (Sensors 2012).
- ``stereo`` (RealSense D4xx class): depth error of a disparity error e is z^2 e / (f b); with
  the 0.08 px sub-pixel RMS Intel quotes for the D4xx, f ~ 640 px and b = 50 mm that is
  2.5 mm at 1 m; block matching makes it strongly correlated; depth in 1 mm units.
- ``tof`` (Azure Kinect class): random error ~1-2 mm at 1 m, well inside the sensor's
  specification (random std <= 17 mm, systematic < 11 mm + 0.1 % of range); multipath makes
  flying pixels on every edge the dominant artefact.
The per-camera depth-scale biases are "a few tenths of a percent", as measured on
factory-calibrated sensors (issue 12); they are a parameter, not a claim about one device.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from lerobot_precise_labels.checks import require_at_least


@dataclass(frozen=True)
class DepthSensorModel:
    """A depth sensor's errors. Axial std at range z: ``sigma_const_m + sigma_linear * z +
    sigma_quadratic_per_m * (z - sigma_quadratic_origin_m)^2``."""

    sigma_const_m: float = 0.0
    sigma_linear: float = 0.0  # m of std per m of range
    sigma_quadratic_per_m: float = 0.0
    sigma_quadratic_origin_m: float = 0.0
    correlated_share: float = 0.0  # share of the axial variance that is spatially correlated
    correlation_px: float = 3.0  # Gaussian correlation length of the correlated part
    scale_bias_std: float = 0.0  # per-camera depth-scale error, drawn once per recording
    quantisation_at_1m_m: float = 0.0  # depth step at 1 m (0: none)
    quantisation_power: float = 0.0  # step grows as z^power (2 for disparity-quantised sensors)
    dropout_probability: float = 0.0  # pixels without depth, anywhere
    edge_dropout_probability: float = 0.0  # pixels without depth on depth edges
    flying_probability: float = 0.0  # edge pixels given a depth between foreground and background
    edge_jump_m: float = 0.02  # a 3x3 depth range above this marks a depth edge

    def __post_init__(self):
        for name in ("sigma_const_m", "sigma_linear", "sigma_quadratic_per_m", "scale_bias_std",
                     "quantisation_at_1m_m", "edge_jump_m"):
            require_at_least(f"DepthSensorModel.{name}", getattr(self, name), 0)
        for name in ("correlated_share", "dropout_probability", "edge_dropout_probability", "flying_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DepthSensorModel.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.correlation_px <= 0:
            raise ValueError(f"DepthSensorModel.correlation_px must be > 0, got {self.correlation_px}")

    def axial_sigma_m(self, z_m: np.ndarray) -> np.ndarray:
        z = np.asarray(z_m, dtype=np.float64)
        return (self.sigma_const_m + self.sigma_linear * z
                + self.sigma_quadratic_per_m * (z - self.sigma_quadratic_origin_m) ** 2)


SENSOR_PRESETS: dict[str, DepthSensorModel] = {
    "none": DepthSensorModel(),
    # the earlier white model (labelling/depth_noise.py): ~1 mm at 1 m, all of it per pixel
    "white": DepthSensorModel(sigma_quadratic_per_m=0.001, dropout_probability=0.01, flying_probability=0.5),
    "structured_light": DepthSensorModel(
        sigma_const_m=0.0012, sigma_quadratic_per_m=0.0019, sigma_quadratic_origin_m=0.4, correlated_share=0.5,
        correlation_px=4.0, scale_bias_std=0.003, quantisation_at_1m_m=0.001, quantisation_power=2.0,
        dropout_probability=0.01, edge_dropout_probability=0.2, flying_probability=0.5),
    "stereo": DepthSensorModel(
        sigma_quadratic_per_m=0.0025, correlated_share=0.7, correlation_px=5.0, scale_bias_std=0.004,
        quantisation_at_1m_m=0.001, dropout_probability=0.02, edge_dropout_probability=0.3, flying_probability=0.3),
    "tof": DepthSensorModel(
        sigma_const_m=0.001, sigma_linear=0.0005, correlated_share=0.3, correlation_px=2.0, scale_bias_std=0.001,
        quantisation_at_1m_m=0.001, dropout_probability=0.005, edge_dropout_probability=0.1, flying_probability=0.8),
}


def sensor_preset(name: str) -> DepthSensorModel:
    if name not in SENSOR_PRESETS:
        raise KeyError(f"unknown sensor preset {name!r}; choose one of {', '.join(SENSOR_PRESETS)}")
    return SENSOR_PRESETS[name]


@dataclass
class CalibrationErrorConfig:
    """A fixed error per camera between the stored and the true calibration. Each camera's
    extrinsic error has exactly these magnitudes, in a random direction."""

    translation_m: float = 0.0
    rotation_deg: float = 0.0
    focal_scale: float = 0.0  # relative error of fx and fy (same sign)
    principal_point_px: float = 0.0

    def __post_init__(self):
        for name, v in asdict(self).items():
            require_at_least(f"CalibrationErrorConfig.{name}", v, 0)

    @property
    def any(self) -> bool:
        return any(v > 0 for v in asdict(self).values())


@dataclass
class RigModelConfig:
    """A simulated rig's departures from clean views: ``RigModelConfig(sensor="structured_light",
    calibration_error=CalibrationErrorConfig(translation_m=0.0015))`` (benchmarks, tests)."""

    sensor: str = "none"  # a key of SENSOR_PRESETS
    calibration_error: CalibrationErrorConfig = field(default_factory=CalibrationErrorConfig)
    radial_k1: float = 0.0  # radial distortion left in the images (the stored K stays pinhole)
    seed: int = 0
    # the per-camera depth-scale error's std, in place of the preset's (None: the preset's)
    scale_bias_std: float | None = None

    def __post_init__(self):
        if isinstance(self.calibration_error, dict):
            self.calibration_error = CalibrationErrorConfig(**self.calibration_error)
        sensor_preset(self.sensor)
        if self.scale_bias_std is not None:
            require_at_least("RigModelConfig.scale_bias_std", self.scale_bias_std, 0)

    def sensor_model(self) -> DepthSensorModel:
        preset = sensor_preset(self.sensor)
        return preset if self.scale_bias_std is None else replace(preset, scale_bias_std=self.scale_bias_std)

    @property
    def enabled(self) -> bool:
        return self.sensor != "none" or self.calibration_error.any or self.radial_k1 != 0.0

    def degrader(self, stream: int = 0) -> RigDegrader:
        """What this rig does to each frame's views of one recording (``stream``: e.g. the episode
        index: per-frame noise differs between streams, per-camera errors do not)."""
        return RigDegrader(self, stream=stream)

    def to_record(self) -> dict:
        return asdict(self)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def _rotvec_matrix(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


def perturbed_calibration(K: np.ndarray, camera_to_world: np.ndarray, err: CalibrationErrorConfig,
                          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The calibration a rig would have stored: the true one with ``err`` applied."""
    T = np.array(camera_to_world, dtype=np.float64)
    if err.rotation_deg > 0:
        T[:3, :3] = _rotvec_matrix(_random_unit(rng) * np.radians(err.rotation_deg)) @ T[:3, :3]
    if err.translation_m > 0:
        T[:3, 3] += _random_unit(rng) * err.translation_m
    K2 = np.array(K, dtype=np.float64)
    if err.focal_scale > 0:
        K2[0, 0] *= 1 + err.focal_scale * rng.choice([-1.0, 1.0])
        K2[1, 1] = K2[0, 0] * K[1, 1] / K[0, 0]
    if err.principal_point_px > 0:
        a = rng.uniform(0, 2 * np.pi)
        K2[0, 2] += err.principal_point_px * np.cos(a)
        K2[1, 2] += err.principal_point_px * np.sin(a)
    return K2, T


def distort_image(img: np.ndarray, K: np.ndarray, k1: float) -> np.ndarray:
    """The image a lens with radial coefficient ``k1`` would have produced (nearest sampling,
    so depth values are never blended across edges)."""
    from scipy.ndimage import map_coordinates
    h, w = img.shape[:2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    r2 = x * x + y * y
    # distorted pixel (u, v) shows the undistorted ray x_u with x_d = x_u (1 + k1 r_u^2);
    # r_u ~ r_d / (1 + k1 r_d^2) is exact to first order in k1
    scale = 1.0 / (1.0 + k1 * r2)
    src_u, src_v = x * scale * K[0, 0] + K[0, 2], y * scale * K[1, 1] + K[1, 2]
    coords = [src_v, src_u]
    if img.ndim == 2:
        return map_coordinates(img, coords, order=0, mode="constant", cval=0.0).astype(img.dtype)
    return np.stack([map_coordinates(img[..., c], coords, order=0, mode="constant", cval=0)
                     for c in range(img.shape[2])], axis=-1).astype(img.dtype)


def degrade_depth(depth_m: np.ndarray, sensor: DepthSensorModel, scale_bias: float,
                  rng: np.random.Generator) -> np.ndarray:
    """One frame of one camera through the sensor model (0 = no depth)."""
    d = np.asarray(depth_m, dtype=np.float64)
    valid = d > 0
    from scipy.ndimage import gaussian_filter, maximum_filter, minimum_filter
    near, far = minimum_filter(d, size=3), maximum_filter(d, size=3)
    edge = (far - near) > sensor.edge_jump_m
    sigma = sensor.axial_sigma_m(d)
    noise = np.zeros_like(d)
    if sensor.correlated_share < 1.0:
        noise += np.sqrt(1.0 - sensor.correlated_share) * rng.standard_normal(d.shape)
    if sensor.correlated_share > 0.0:
        # a Gaussian-filtered white field has std 1 / (2 sqrt(pi) s) for s >= ~1 px: rescale to 1
        field_ = gaussian_filter(rng.standard_normal(d.shape), sensor.correlation_px, mode="wrap")
        noise += np.sqrt(sensor.correlated_share) * field_ * (2.0 * np.sqrt(np.pi) * sensor.correlation_px)
    out = d * (1.0 + scale_bias) + sigma * noise
    if sensor.flying_probability > 0:
        flying = edge & (rng.random(d.shape) < sensor.flying_probability)
        out = np.where(flying, near + rng.random(d.shape) * (far - near), out)
    if sensor.quantisation_at_1m_m > 0:
        step = sensor.quantisation_at_1m_m * np.maximum(out, 1e-3) ** sensor.quantisation_power
        out = np.round(out / step) * step
    drop = rng.random(d.shape) < sensor.dropout_probability
    if sensor.edge_dropout_probability > 0:
        drop |= edge & (rng.random(d.shape) < sensor.edge_dropout_probability)
    out[drop | ~valid] = 0.0
    return out.astype(np.float32)


class RigDegrader:
    """Applies a :class:`RigModelConfig` to each frame's views (a list of CameraFrame-likes with
    ``rgb``, ``depth_m``, ``K``, ``camera_to_world``). Per-camera draws (scale bias, calibration
    error) are made once per camera index and kept for the whole recording."""

    def __init__(self, cfg: RigModelConfig, stream: int = 0):
        """``stream``: e.g. the episode index, so that episodes get different per-frame noise
        while the per-camera errors (a property of the rig) stay the same."""
        self.cfg = cfg
        self.sensor = cfg.sensor_model()
        self._per_camera: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        self._rng = np.random.default_rng([cfg.seed, 1, stream])

    def camera_errors(self, index: int, K: np.ndarray, camera_to_world: np.ndarray):
        if index not in self._per_camera:
            rng = np.random.default_rng([self.cfg.seed, 0, index])
            scale = float(rng.standard_normal() * self.sensor.scale_bias_std)
            K_stored, T_stored = perturbed_calibration(K, camera_to_world, self.cfg.calibration_error, rng)
            self._per_camera[index] = (scale, K_stored, T_stored)
        return self._per_camera[index]

    def __call__(self, views: list) -> list:
        if not self.cfg.enabled:
            return views
        out = []
        for i, v in enumerate(views):
            scale, K_stored, T_stored = self.camera_errors(i, v.K, v.camera_to_world)
            rgb, depth = v.rgb, v.depth_m
            if self.cfg.radial_k1:
                k1 = self.cfg.radial_k1
                rgb, depth = distort_image(rgb, v.K, k1), distort_image(depth, v.K, k1)
            if self.cfg.sensor != "none":
                depth = degrade_depth(depth, self.sensor, scale, self._rng)
            out.append(replace(v, rgb=rgb, depth_m=depth, K=K_stored, camera_to_world=T_stored))
        return out
