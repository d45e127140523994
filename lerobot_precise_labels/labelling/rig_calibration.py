"""`lerobot-precise-labels calibrate`: attach a rig's calibration to a recorded LeRobot dataset.

``lerobot-record`` (LeRobot 0.6.1) stores a RealSense camera as ``observation.images.<cam>``
(RGB) and ``observation.images.<cam>_depth`` (``info.is_depth_map``) and stores no calibration.
The labeller needs, per camera, the intrinsics (K and lens distortion) and the camera-to-world
extrinsics. This command reads them from a calibration file and writes them into each camera
feature's ``info["calibration"]`` (where the converter puts them, see docs/dataset.md), by
rewriting ``meta/info.json`` atomically; no frame is touched.

Calibration file (``--calibration=rig.yaml`` or ``.json``): a mapping ``cameras: {<cam>: ...}``
where each camera gives

- ``K`` (3x3), ``distortion`` (OpenCV order k1, k2, p1, p2[, k3]; optional), ``camera_to_world``
  (4x4, OpenCV axes: x right, y down, z forward), ``height``/``width`` (pixels), inline; or
- ``intrinsics: path`` to an OpenCV calibration YAML (``camera_matrix``,
  ``distortion_coefficients``, ``image_width``, ``image_height``, as ``cv2.FileStorage`` writes
  it) or a ROS ``camera_info`` YAML, with ``camera_to_world`` inline or as a path to a text
  file of 16 numbers (a 4x4 matrix; ``extrinsic: path`` is accepted too).

Relative paths are relative to the calibration file. Refused, naming camera and file: a camera
the dataset does not have, an image size that differs from the feature's shape, a
camera-to-world that is not a rigid transform, a K that is not a pinhole matrix.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

RIGID_TOL = 1e-5  # |R^T R - I| and |det R - 1| above this: not a rotation


class CalibrationError(ValueError):
    """A calibration file or dataset that cannot be used; the message says which and why."""


@dataclass
class CameraCalibration:
    K: np.ndarray
    camera_to_world: np.ndarray
    height: int
    width: int
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def validate(self, where: str) -> None:
        K, T = np.asarray(self.K, dtype=np.float64), np.asarray(self.camera_to_world, dtype=np.float64)
        # NaN passes every comparison below unnoticed (and is not JSON outside Python): refused first
        for name, value in (("K", K), ("camera_to_world", T), ("distortion", np.asarray(self.distortion, float))):
            if not np.all(np.isfinite(value)):
                raise CalibrationError(f"{where}: {name} has non-finite entries (NaN or infinite): "
                                       f"{np.asarray(value).tolist()}")
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9 or np.any(K[[1, 2, 2], [0, 0, 1]]):
            raise CalibrationError(f"{where}: K must be a 3x3 pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
                                   f"with fx, fy > 0; got {K.tolist()}")
        if T.shape != (4, 4):
            raise CalibrationError(f"{where}: camera_to_world must be 4x4, got shape {T.shape}")
        R = T[:3, :3]
        if (np.abs(R.T @ R - np.eye(3)).max() > RIGID_TOL or abs(np.linalg.det(R) - 1) > RIGID_TOL
                or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9):
            raise CalibrationError(f"{where}: camera_to_world is not a rigid transform (rotation not orthonormal "
                                   f"with det +1, or last row not [0, 0, 0, 1]): {T.round(6).tolist()}")
        if self.height <= 0 or self.width <= 0:
            raise CalibrationError(f"{where}: height and width must be > 0, got {self.height}x{self.width}")
        cx, cy = K[0, 2], K[1, 2]
        # pixel centres at integer coordinates: the image spans -0.5 .. W - 0.5
        if not (-0.5 <= cx <= self.width - 0.5 and -0.5 <= cy <= self.height - 0.5):
            raise CalibrationError(f"{where}: the principal point (cx, cy) = ({cx:g}, {cy:g}) px lies outside the "
                                   f"{self.width}x{self.height} image (-0.5 <= cx <= {self.width - 0.5:g}, "
                                   f"-0.5 <= cy <= {self.height - 0.5:g}): are the image size and K from the same "
                                   "resolution?")
        if len(self.distortion) not in (0, 4, 5, 8):
            raise CalibrationError(f"{where}: distortion must have 4, 5 or 8 OpenCV coefficients, "
                                   f"got {len(self.distortion)}")

    def entry(self) -> dict:
        """The feature ``info["calibration"]`` entry (the converter's format plus distortion)."""
        entry = {"K": np.asarray(self.K).round(9).tolist(), "height": int(self.height), "width": int(self.width),
                 "convention": "opencv (x right, y down, z forward); row 0 at the top; depth = metric z",
                 "mount": "world", "camera_to_world": np.asarray(self.camera_to_world).round(9).tolist()}
        if len(self.distortion) and np.any(self.distortion):
            entry["distortion"] = [float(v) for v in self.distortion]
        return entry


def _load_mapping(path: Path) -> dict:
    text = path.read_text()
    if path.suffix == ".json":
        return json.loads(text)
    import yaml

    if text.lstrip().startswith("%YAML"):  # OpenCV FileStorage: let OpenCV read it
        return _read_opencv_yaml(path)
    return yaml.safe_load(text)


def _read_opencv_yaml(path: Path) -> dict:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        def mat(*names):
            for n in names:
                node = fs.getNode(n)
                if not node.empty():
                    return node.mat()
            return None

        def num(*names):
            for n in names:
                node = fs.getNode(n)
                if not node.empty():
                    return int(node.real())
            return None

        return {"K": mat("camera_matrix", "K"), "distortion": mat("distortion_coefficients", "dist_coeffs", "D"),
                "width": num("image_width", "width"), "height": num("image_height", "height"),
                "camera_to_world": mat("camera_to_world")}
    finally:
        fs.release()


def _intrinsics_from(d: dict, where: str) -> dict:
    """K, distortion, width, height from our keys, OpenCV's or ROS camera_info's."""
    if "camera_matrix" in d and isinstance(d["camera_matrix"], dict):  # ROS camera_info
        K = np.asarray(d["camera_matrix"]["data"], dtype=np.float64).reshape(3, 3)
        dist = np.asarray((d.get("distortion_coefficients") or {}).get("data", []), dtype=np.float64)
        model = d.get("distortion_model", "plumb_bob")
        if model not in ("plumb_bob", "rational_polynomial") and np.any(dist):
            raise CalibrationError(f"{where}: distortion_model {model!r} is not supported (plumb_bob or "
                                   f"rational_polynomial, OpenCV's)")
        return {"K": K, "distortion": dist, "width": d.get("image_width"), "height": d.get("image_height")}
    K = d.get("K", d.get("camera_matrix"))
    if K is None:
        raise CalibrationError(f"{where}: no intrinsics (K, camera_matrix, or an intrinsics file)")
    dist = d.get("distortion", d.get("distortion_coefficients"))
    return {"K": np.asarray(K, dtype=np.float64).reshape(3, 3),
            "distortion": np.zeros(0) if dist is None else np.asarray(dist, dtype=np.float64).ravel(),
            "width": d.get("width", d.get("image_width")), "height": d.get("height", d.get("image_height"))}


def read_rig_calibration(path: Path) -> dict[str, CameraCalibration]:
    """Every camera's calibration from a rig calibration file (see the module docstring)."""
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such calibration file")
    try:
        data = _load_mapping(path)
    except Exception as e:  # noqa: BLE001  (YAML/JSON/OpenCV parse errors, reported with the file)
        raise CalibrationError(f"{path}: not a readable calibration file ({e})") from e
    cams = (data or {}).get("cameras") if isinstance(data, dict) else None
    if not isinstance(cams, dict) or not cams:
        raise CalibrationError(f"{path}: expected a mapping 'cameras: {{<camera name>: ...}}'")
    out = {}
    for name, spec in cams.items():
        where = f"{path}: camera {name!r}"
        if not isinstance(spec, dict):
            raise CalibrationError(f"{where}: expected a mapping, got {type(spec).__name__}")
        d = dict(spec)
        if "intrinsics" in d:
            d = {**_load_mapping(path.parent / d["intrinsics"]), **{k: v for k, v in d.items() if k != "intrinsics"}}
        intr = _intrinsics_from(d, where)
        T = d.get("camera_to_world", d.get("extrinsic"))
        if isinstance(T, str):
            T = np.loadtxt(path.parent / T)
        if T is None:
            raise CalibrationError(f"{where}: no camera_to_world (a 4x4 matrix or a file of one)")
        if intr["width"] is None or intr["height"] is None:
            raise CalibrationError(f"{where}: image width and height are needed")
        cal = CameraCalibration(K=intr["K"], camera_to_world=np.asarray(T, dtype=np.float64).reshape(4, 4),
                                height=int(intr["height"]), width=int(intr["width"]), distortion=intr["distortion"])
        cal.validate(where)
        out[str(name)] = cal
    return out


def dataset_cameras(features: dict) -> dict[str, tuple[str, str]]:
    """Cameras with RGB and depth in a dataset: name -> (rgb key, depth key). Both namings:
    ours (``observation.depth.<cam>``) and lerobot-record's (``observation.images.<cam>_depth``)."""
    out = {}
    for key, ft in features.items():
        info = ft.get("info") or {}
        if key.startswith("observation.depth."):
            cam = key.split(".", 2)[2]
        elif key.startswith("observation.images.") and key.endswith("_depth") and info.get("is_depth_map"):
            cam = key.split(".", 2)[2].removesuffix("_depth")
        else:
            continue
        rgb = f"observation.images.{cam}"
        if rgb in features:
            out[cam] = (rgb, key)
    return out


@dataclass
class CalibrateConfig:
    """Attach a rig's calibration (intrinsics, distortion, camera-to-world) to a dataset's cameras."""

    root: Path = Path("data/recorded")
    calibration: Path = Path("rig.yaml")

    def __post_init__(self):
        self.root, self.calibration = Path(self.root), Path(self.calibration)


def calibrate(cfg: CalibrateConfig) -> dict:
    info_path = cfg.root / "meta" / "info.json"
    if not info_path.exists():
        raise CalibrationError(f"{cfg.root}: not a LeRobot dataset (no meta/info.json)")
    info = json.loads(info_path.read_text())
    features = info["features"]
    cams = dataset_cameras(features)
    if not cams:
        raise CalibrationError(f"{cfg.root}: no RGB + depth camera pairs (observation.images.<cam> with "
                               f"observation.images.<cam>_depth or observation.depth.<cam>)")
    rig = read_rig_calibration(cfg.calibration)
    unknown = sorted(set(rig) - set(cams))
    if unknown:
        raise CalibrationError(f"{cfg.calibration}: cameras {unknown} are not in {cfg.root} "
                               f"(it has {sorted(cams)})")
    for cam, cal in rig.items():
        for key in cams[cam]:
            h, w = features[key]["shape"][:2]
            if (h, w) != (cal.height, cal.width):
                raise CalibrationError(f"{cfg.calibration}: camera {cam!r} is calibrated at {cal.height}x{cal.width} "
                                       f"px but {key} in {cfg.root} is {h}x{w}")
    for cam, cal in rig.items():
        for key in cams[cam]:
            features[key].setdefault("info", {})
            features[key]["info"] = {**(features[key]["info"] or {}), "calibration": cal.entry()}
    tmp = info_path.with_name(info_path.name + ".tmp")
    tmp.write_text(json.dumps(info, indent=4))
    os.replace(tmp, info_path)
    missing = sorted(set(cams) - set(rig))
    if missing:
        print(f"calibrate: cameras {missing} of {cfg.root} have no calibration in {cfg.calibration}; "
              "the labeller will refuse them", file=sys.stderr)
    return {"root": str(cfg.root), "calibrated": sorted(rig), "uncalibrated": missing,
            "distortion": sorted(c for c, cal in rig.items() if len(cal.distortion) and np.any(cal.distortion))}


def undistort_views(rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray, distortion) -> tuple[np.ndarray, np.ndarray]:
    """RGB (linear) and depth (nearest: no depth is blended across an edge) undistorted to the
    pinhole camera K."""
    import cv2

    h, w = depth_m.shape
    m1, m2 = cv2.initUndistortRectifyMap(K, np.asarray(distortion, dtype=np.float64), None, K, (w, h), cv2.CV_32FC1)
    return (cv2.remap(rgb, m1, m2, cv2.INTER_LINEAR),
            cv2.remap(depth_m.astype(np.float32), m1, m2, cv2.INTER_NEAREST))
