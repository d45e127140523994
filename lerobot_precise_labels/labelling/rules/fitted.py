"""``fitted``: a linear window model of ``setpoint - pose`` fitted on a TD dataset's own (realised
pose, commanded setpoint) pairs (``lerobot-precise-labels fit-action-model``): for a robot whose
controller is a black box, a few TD demonstrations calibrate it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from lerobot_precise_labels.labelling.rules.base import ActionRuleConfig, GripperLeads
from lerobot_precise_labels.labelling.rules.window import WindowFilter, WindowModel


@ActionRuleConfig.register_subclass("fitted")
@dataclass
class FittedConfig(ActionRuleConfig):
    """A linear window model fitted on TD data (``lerobot-precise-labels fit-action-model``)."""

    model: Path | None = None
    # the model file's own gripper leads replace gripper_lead_frames and gripper_release_lead_frames
    # unless this is false
    use_model_gripper_lead: bool = True

    needs_action_model: ClassVar[bool] = True

    def validate(self) -> None:
        super().validate()
        if self.model is None:
            raise ValueError("--labeller.action.type=fitted needs --labeller.action.model=FILE "
                             "(made by `lerobot-precise-labels fit-action-model`)")
        self.model = Path(self.model)
        if not self.model.exists():
            raise FileNotFoundError(f"--labeller.action.model={self.model}: no such file")

    def to_record(self) -> dict:
        record = super().to_record()
        record["model"] = str(self.model)
        record["model_content"] = WindowModel.load(self.model).to_dict()  # the dataset keeps the model itself
        return record

    def window_filter(self) -> WindowFilter:
        return WindowModel.load(self.model).filter()

    def gripper_leads(self) -> GripperLeads:
        if self.use_model_gripper_lead:
            return WindowModel.load(self.model).gripper_leads()
        return super().gripper_leads()

    def describe(self) -> str:
        return "the setpoint predicted from a window of estimated poses by a linear model fitted on TD data"

    @classmethod
    def benchmark_variants(cls, action_model: Path) -> dict[str, ActionRuleConfig]:
        return {"fitted": cls(model=action_model)}
