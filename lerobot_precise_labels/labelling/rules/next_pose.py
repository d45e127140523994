"""``next_pose``: action[t] = the realised pose at t + frames (the paper's rule with frames=1).

It ignores the controller: a PD-controlled arm lags its setpoint, so the pose at t+1 under-
commands every motion; kept as the paper's baseline.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.labelling.rules.base import ActionRuleConfig
from lerobot_precise_labels.labelling.rules.window import WindowFilter


@ActionRuleConfig.register_subclass("next_pose")
@dataclass
class NextPoseConfig(ActionRuleConfig):
    """action[t] = pose at t + frames (the paper's rule with frames=1)."""

    frames: int = 1

    def validate(self) -> None:
        super().validate()
        require_at_least("--labeller.action.frames", self.frames, 1)

    def window_filter(self) -> WindowFilter:
        return WindowFilter(offsets=[self.frames], position_weights=[1.0], rotation_weights=[1.0])

    def describe(self) -> str:
        return f"the estimated pose at t+{self.frames}"

    @classmethod
    def benchmark_variants(cls, action_model: Path) -> dict[str, ActionRuleConfig]:
        # the paper's rule, and the lead that best matches a PD arm's lag at 20 Hz
        return {"next_pose_1": cls(frames=1), "next_pose_4": cls(frames=4)}
