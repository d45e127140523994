"""Feature specs of the dataset contract (:mod:`lerobot_precise_labels.contract`) for a
simulated rig, and the simulator's tool state and OSC action as contract vectors."""

from __future__ import annotations

from lerobot_precise_labels.contract import (
    ACTION_DIM,
    ACTION_KEY,
    ACTION_NAMES,
    AUDIT_COMMANDED_ACTION,
    AUDIT_TRUE_STATE,
    EMBODIMENT_CODES,
    ENVIRONMENT_STATE_KEY,
    ROLE_CODES,
    STATE_DIM,
    STATE_KEY,
    STATE_NAMES,
    STATE_SOURCE_CODES,
    depth_key,
    rgb_key,
)
from lerobot_precise_labels.sim.object_state import environment_state_names, has_environment_state
from lerobot_precise_labels.sim.rig import RigConfig


def _int_feature(codes: dict | None = None) -> dict:
    feature = {"dtype": "int64", "shape": (1,), "names": None}
    if codes is not None:
        feature["info"] = {"codes": dict(codes)}
    return feature


def build_features(rig: RigConfig, calibration: dict[str, dict], task_id: str | None = None,
                   reconstruction: bool = True, policy: bool = True) -> dict:
    """LeRobot feature spec for a rig; ``calibration`` maps camera name -> calibration dict.

    With ``task_id``, ``observation.environment_state`` (the task objects' poses, for
    low-dimensional policies) is included. ``reconstruction`` / ``policy`` false leave out the
    rig's RGB-D views / the policy's RGB views.
    """
    hw = ["height", "width", "channels"]
    features: dict = {}
    for cam in rig.policy_cameras if policy else ():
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
    features[STATE_KEY] = {"dtype": "float32", "shape": (STATE_DIM,), "names": STATE_NAMES}
    features[ACTION_KEY] = {"dtype": "float32", "shape": (ACTION_DIM,), "names": ACTION_NAMES}
    if has_environment_state(task_id):
        names = environment_state_names(task_id)
        features[ENVIRONMENT_STATE_KEY] = {"dtype": "float32", "shape": (len(names),), "names": names}
    features[AUDIT_TRUE_STATE] = {"dtype": "float32", "shape": (STATE_DIM,), "names": STATE_NAMES}
    features[AUDIT_COMMANDED_ACTION] = {"dtype": "float32", "shape": (ACTION_DIM,), "names": ACTION_NAMES}
    features["audit.embodiment"] = _int_feature(EMBODIMENT_CODES)
    features["audit.role"] = _int_feature(ROLE_CODES)
    features["audit.state_source"] = _int_feature(STATE_SOURCE_CODES)
    features["audit.source_episode"] = _int_feature()
    return features
