"""The dataset contract: one schema for robot (TD) and human (HD) demonstrations, so they merge.

Feature keys
- ``observation.images.agentview``, ``observation.images.wrist``: policy RGB, 84x84 video.
- ``observation.images.<rig camera>``: reconstruction RGB (the labeller segments by colour).
- ``observation.depth.<rig camera>``: reconstruction depth, LeRobot native depth video
  (``info.is_depth_map``), metres in; read back in the unit ``depth_output_unit`` (mm default).
- ``observation.state`` float32[10]: tool position (m) + 6D rotation + finger opening (m).
- ``action`` float32[10]: target position (m) + 6D rotation + gripper command (-1 open, +1 close).
- ``audit.*``: ground truth and provenance, never read by a policy (no ``observation.`` /
  ``action`` prefix): ``audit.true_state`` [10], ``audit.commanded_action`` [10],
  ``audit.embodiment`` (0 panda, 1 iiwa), ``audit.role`` (0 td, 1 hd),
  ``audit.state_source`` (0 simulator proprioception, 1 ground-truth placeholder, 2 estimated
  by the labeller), ``audit.source_episode`` (demo index in the source file).

Calibration lives in each camera feature's ``info["calibration"]`` (it survives LeRobot's
load, aggregation and merging; the top level of ``info.json`` does not): ``K`` (3x3),
``camera_to_world`` (4x4, OpenCV axes) for world-mounted cameras, ``camera_to_tool`` for the
gripper-mounted wrist camera, ``height``/``width`` in pixels.
"""

from __future__ import annotations

import numpy as np

from lerobot_precise_labels.geometry import rot6d_from_matrix, rot6d_from_rotvec
from lerobot_precise_labels.sim.ground_truth import ToolState
from lerobot_precise_labels.sim.object_state import ENVIRONMENT_STATE_KEY, OBJECT_BODIES, environment_state_names
from lerobot_precise_labels.sim.rig import RigConfig

ROBOT_TYPE = "panda_gripper"  # the tool is the embodiment that TD and HD share
STATE_KEY = "observation.state"
ACTION_KEY = "action"
STATE_NAMES = ["x_m", "y_m", "z_m", "r6d_0", "r6d_1", "r6d_2", "r6d_3", "r6d_4", "r6d_5", "opening_m"]
ACTION_NAMES = ["x_m", "y_m", "z_m", "r6d_0", "r6d_1", "r6d_2", "r6d_3", "r6d_4", "r6d_5", "gripper"]
EMBODIMENT_CODES = {"panda": 0, "iiwa": 1}
ROLE_CODES = {"td": 0, "hd": 1}
STATE_SOURCE_CODES = {"proprioception": 0, "ground_truth_placeholder": 1, "estimated": 2}
AUDIT_TRUE_STATE = "audit.true_state"
AUDIT_COMMANDED_ACTION = "audit.commanded_action"


def rgb_key(camera: str) -> str:
    return f"observation.images.{camera}"


def depth_key(camera: str) -> str:
    return f"observation.depth.{camera}"


def _int_feature(codes: dict | None = None) -> dict:
    feature = {"dtype": "int64", "shape": (1,), "names": None}
    if codes is not None:
        feature["info"] = {"codes": dict(codes)}
    return feature


def build_features(rig: RigConfig, calibration: dict[str, dict], task_id: str | None = None,
                   reconstruction: bool = True) -> dict:
    """LeRobot feature spec for a rig; ``calibration`` maps camera name -> calibration dict.

    With ``task_id``, ``observation.environment_state`` (the task objects' poses, for
    low-dimensional policies) is included.
    """
    hw = ["height", "width", "channels"]
    features: dict = {}
    for cam in rig.policy_cameras:
        features[rgb_key(cam)] = {
            "dtype": "video", "shape": (rig.policy_height_px, rig.policy_width_px, 3), "names": hw,
            "info": {"calibration": calibration[cam]},
        }
    for cam in rig.reconstruction_camera_names if reconstruction else ():
        shape = (rig.reconstruction_height_px, rig.reconstruction_width_px)
        features[rgb_key(cam)] = {"dtype": "video", "shape": (*shape, 3), "names": hw,
                                  "info": {"calibration": calibration[cam]}}
        features[depth_key(cam)] = {"dtype": "video", "shape": (*shape, 1), "names": hw,
                                    "info": {"is_depth_map": True, "calibration": calibration[cam]}}
    features[STATE_KEY] = {"dtype": "float32", "shape": (10,), "names": STATE_NAMES}
    features[ACTION_KEY] = {"dtype": "float32", "shape": (10,), "names": ACTION_NAMES}
    if task_id in OBJECT_BODIES:
        names = environment_state_names(task_id)
        features[ENVIRONMENT_STATE_KEY] = {"dtype": "float32", "shape": (len(names),), "names": names}
    features[AUDIT_TRUE_STATE] = {"dtype": "float32", "shape": (10,), "names": STATE_NAMES}
    features[AUDIT_COMMANDED_ACTION] = {"dtype": "float32", "shape": (10,), "names": ACTION_NAMES}
    features["audit.embodiment"] = _int_feature(EMBODIMENT_CODES)
    features["audit.role"] = _int_feature(ROLE_CODES)
    features["audit.state_source"] = _int_feature(STATE_SOURCE_CODES)
    features["audit.source_episode"] = _int_feature()
    return features


def state_vector(tool: ToolState) -> np.ndarray:
    return np.concatenate([tool.pos_m, rot6d_from_matrix(tool.rot), [tool.opening_m]]).astype(np.float32)


def action_vector(env_action: np.ndarray) -> np.ndarray:
    """robosuite absolute OSC action [pos, rotvec, gripper] -> [pos, 6D, gripper]."""
    a = np.asarray(env_action, dtype=np.float64)
    return np.concatenate([a[:3], rot6d_from_rotvec(a[3:6]), [a[6]]]).astype(np.float32)


def calibration_entry(K: np.ndarray, height_px: int, width_px: int, *, camera_to_world=None,
                      camera_to_tool=None) -> dict:
    entry = {"K": np.asarray(K).round(9).tolist(), "height": int(height_px), "width": int(width_px),
             "convention": "opencv (x right, y down, z forward); row 0 at the top; depth = metric z"}
    if camera_to_world is not None:
        entry["mount"] = "world"
        entry["camera_to_world"] = np.asarray(camera_to_world).round(9).tolist()
    if camera_to_tool is not None:
        entry["mount"] = "tool"
        entry["camera_to_tool"] = np.asarray(camera_to_tool).round(9).tolist()
    return entry


def read_calibration(features: dict, camera: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(K, camera_to_world or None) of a camera from a dataset's features."""
    cal = features[rgb_key(camera)]["info"]["calibration"]
    T = cal.get("camera_to_world")
    return np.asarray(cal["K"], dtype=np.float64), (None if T is None else np.asarray(T, dtype=np.float64))
