"""What every action rule is: a registered config that knows how to turn a realised tool
trajectory into the setpoints a robot's controller needs.

A rule is one module in this package defining a subclass of :class:`ActionRuleConfig`,
registered with ``@ActionRuleConfig.register_subclass("name")`` (draccus, as LeRobot registers
its configs); the package imports every module it holds, so the new rule is then a choice of
``--labeller.action.type=name``, of the executability benchmark and of the dataset card. A rule
implements :meth:`~ActionRuleConfig.window_filter` (its weights over neighbouring frames) and
:meth:`~ActionRuleConfig.describe`; it may override the gripper leads, a refinement after the
filter and the variants the benchmarks run.
"""

from __future__ import annotations

from dataclasses import asdict, astuple, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import draccus
import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.contract import upgrade_rule_record

if TYPE_CHECKING:
    from lerobot_precise_labels.labelling.rules.window import WindowFilter

# The rule a flag-less `label` uses, chosen by benchmarks/executability.py (docs/actions.md
# says why; the latest runs: docs/results/2026-12-18-executability_n20.md).
DEFAULT_RULE = "controller_inverse"


@dataclass(frozen=True)
class GripperLeads:
    """How many frames the gripper command leads the finger motion it causes, per direction."""

    # The command reads the finger motion over the next this-many frames, one lead per direction,
    # because the gripper lags differently each way. robosuite's Panda fingers move more than 1 mm
    # the frame after a close command (64 of 64 commands), but a released grip creeps first: 3-6
    # frames to 1 mm (40 releases of 31-49 mm wide objects). 48 episodes (six tasks, Panda and
    # iiwa, seed 100; not the benchmarks' episodes), true openings: the rule with these leads
    # matches the commands on 99.88% of 13,603 frames; the former rule (one lead of 2 frames,
    # read frame by frame) on 98.40%.
    close_frames: int = 1
    release_frames: int = 5


@dataclass
class RefinementPass:
    """One pass of a rule's refinement (``ilc``): the simulated arm's tracking error, before
    that pass's update."""

    position_mm_median: float
    position_mm_p95: float
    rotation_deg_median: float

    def as_row(self) -> tuple[float, float, float]:
        """The pass as one row of ``EpisodeLabels.refinement`` (arrays cross the worker pool)."""
        return astuple(self)

    @classmethod
    def from_row(cls, row) -> RefinementPass:
        """The inverse of :meth:`as_row`, rounded as the label summary records it."""
        return cls(*(round(float(v), 3) for v in row))


@dataclass
class ActionRuleConfig(draccus.ChoiceRegistry):
    """How ``action[t]`` is built from the realised trajectory (a draccus choice:
    ``--labeller.action.type=...``)."""

    # the gripper command's lead over the finger motion, closing and opening (GripperLeads says
    # why these defaults)
    gripper_lead_frames: int = GripperLeads.close_frames
    gripper_release_lead_frames: int = GripperLeads.release_frames

    # whether refine() simulates the arm (ilc): then the actions are not the window filter's
    # alone, and an analysis of the filter (the executability benchmark's noise sensitivity)
    # does not describe the rule
    simulates_arm: ClassVar[bool] = False
    # whether the rule reads a model fitted on TD data (`fit-action-model`): the benchmarks fit
    # one before they run it
    needs_action_model: ClassVar[bool] = False

    @classmethod
    def default_choice_name(cls) -> str:
        # `--labeller.action.smoothing_window_frames=12` without `.type=` refines the default rule
        return DEFAULT_RULE

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    def validate(self) -> None:
        for name in ("gripper_lead_frames", "gripper_release_lead_frames"):
            require_at_least(f"--labeller.action.{name}", getattr(self, name), 0)

    def to_record(self) -> dict:
        """What the dataset's meta and card record: the rule's name and every parameter."""
        return {"type": self.type, **asdict(self)}

    # -- what a rule does ------------------------------------------------------------------
    def window_filter(self) -> WindowFilter:
        """The rule's weights over neighbouring frames (rules/window.py)."""
        raise NotImplementedError(f"action rule {self.type!r} defines no window_filter()")

    def describe(self) -> str:
        """One phrase for the dataset card: ``action[t]`` is <this>."""
        raise NotImplementedError(f"action rule {self.type!r} defines no describe()")

    def gripper_leads(self) -> GripperLeads:
        return GripperLeads(int(self.gripper_lead_frames), int(self.gripper_release_lead_frames))

    def refine(self, action: np.ndarray, pos_m: np.ndarray, rot: np.ndarray
               ) -> tuple[np.ndarray, list[RefinementPass]]:
        """The (T, 10) actions after the rule's refinement of its filter's setpoints (and the
        gripper commands) for the trajectory ``pos_m`` / ``rot``, and the tracking error of each
        refinement pass (the labeller records it per episode); the window filters have none."""
        return action, []

    @classmethod
    def benchmark_variants(cls, action_model: Path) -> dict[str, ActionRuleConfig]:
        """The named settings of this rule that the executability and policy benchmarks run
        (``action_model``: where the benchmark keeps the model fitted on its TD data)."""
        return {cls.get_choice_name(cls): cls()}


def rule_from_record(record: dict) -> ActionRuleConfig:
    """Inverse of :meth:`ActionRuleConfig.to_record` (for resumes, workers and cards)."""
    record = dict(record)
    name = record.pop("type", None)
    known = ActionRuleConfig.get_known_choices()
    if name not in known:
        raise ValueError(f"unknown action rule {name!r} (known: {', '.join(sorted(known))})")
    cls = known[name]
    record.pop("model_content", None)
    record = upgrade_rule_record(record)  # the contract's one upgrade path
    fields = cls.__dataclass_fields__
    return cls(**{k: v for k, v in record.items() if k in fields})


def default_rule() -> ActionRuleConfig:
    return ActionRuleConfig.get_choice_class(DEFAULT_RULE)()


def benchmark_rules(action_model: Path) -> dict[str, ActionRuleConfig]:
    """Every registered rule's benchmark settings, by name, in registration order."""
    out: dict[str, ActionRuleConfig] = {}
    for cls in dict.fromkeys(ActionRuleConfig.get_known_choices().values()):
        out.update(cls.benchmark_variants(action_model))
    return out
