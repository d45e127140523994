"""Action-label rules: from a realised tool trajectory to the setpoints a robot's controller needs.

One module per rule, each registering a subclass of :class:`ActionRuleConfig` (base.py says
what a rule implements); importing this package imports every module in it, so a new rule is
one new file here. The built-in rules:

- ``next_pose`` (``frames=k``): the pose at t+k; k=1 is the paper's rule, kept as baseline.
- ``controller_inverse`` (the default): the setpoint the robot's PD pose controller needs.
- ``fitted``: a linear window model fitted on TD data, for a controller that is a black box.
- ``ilc``: ``controller_inverse`` refined by iterative learning control on the simulated arm.

The window rules are linear filters over neighbouring frames, run by one engine (window.py).
The gripper channel is read off the finger opening, leading it by the gripper's own lag, one
per direction (``gripper_lead_frames`` for closing, ``gripper_release_lead_frames`` for opening;
``fitted`` measures both on the TD data).
"""

from __future__ import annotations

import importlib
import pkgutil

import numpy as np

from lerobot_precise_labels.labelling.rules.base import (
    DEFAULT_RULE,
    ActionRuleConfig,
    GripperLeads,
    RefinementPass,
    benchmark_rules,
    default_rule,
    rule_from_record,
)
from lerobot_precise_labels.labelling.rules.window import (
    MODEL_FORMAT,
    WindowFilter,
    WindowModel,
    apply_window_filter,
    fit_window_model,
    window_coordinates,
)

_NOT_RULES = {"base", "window"}
for _module in pkgutil.iter_modules(__path__):
    if _module.name not in _NOT_RULES:
        importlib.import_module(f"{__name__}.{_module.name}")

from lerobot_precise_labels.labelling.rules.controller_inverse import ControllerInverseConfig  # noqa: E402
from lerobot_precise_labels.labelling.rules.fitted import FittedConfig  # noqa: E402
from lerobot_precise_labels.labelling.rules.ilc import IlcConfig, refine_by_ilc  # noqa: E402
from lerobot_precise_labels.labelling.rules.next_pose import NextPoseConfig  # noqa: E402


def setpoints(pos_m: np.ndarray, rot: np.ndarray, rule: ActionRuleConfig) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) positions and (T, 3, 3) rotations of the action labels of a trajectory under
    ``rule``'s window filter (for ``ilc``, its starting point: its refinement needs the gripper
    channel too)."""
    rule.validate()
    return apply_window_filter(np.asarray(pos_m, np.float64), np.asarray(rot, np.float64), rule.window_filter())


__all__ = [
    "DEFAULT_RULE", "MODEL_FORMAT", "ActionRuleConfig", "ControllerInverseConfig", "FittedConfig", "GripperLeads",
    "IlcConfig", "NextPoseConfig", "RefinementPass", "WindowFilter", "WindowModel", "apply_window_filter",
    "benchmark_rules", "default_rule", "fit_window_model", "refine_by_ilc", "rule_from_record", "setpoints",
    "window_coordinates",
]
