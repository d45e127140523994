"""Publishing a labelled (or mixed) dataset to the Hugging Face Hub with LeRobot's ``push_to_hub``.

Pushing is the last step and never touches the local dataset: when it fails, the dataset on
disk is complete and the error says so. Before anything is uploaded, access is checked
once, without retries: offline mode, a missing token or an unreachable endpoint fail within
seconds with a message naming the cause (``HF_ENDPOINT`` and ``HF_TOKEN`` are honoured, as
``huggingface_hub`` honours them).
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from lerobot_precise_labels.compat.hf_card_validation import card_validated_at_endpoint
from lerobot_precise_labels.contract import ACCURACY_FILE, read_sidecar


class HubPushError(RuntimeError):
    """The Hub cannot be reached or refuses the push; the message says why."""


@dataclass
class PushConfig:
    """Push a local LeRobot dataset made by this package to the Hub."""

    root: Path = Path("data/lift_iiwa_labelled")
    repo_id: str = "user/lift_iiwa_labelled"
    private: bool = False
    timeout_s: float = 10.0  # for the access check; the upload itself is huggingface_hub's

    def __post_init__(self):
        self.root = Path(self.root)
        if self.repo_id.count("/") != 1 or not all(self.repo_id.split("/")):
            raise ValueError(f"--repo_id must be 'user_or_org/name', got {self.repo_id!r}")


def check_hub_access(timeout_s: float = 10.0) -> str:
    """The token to push with, after one quick authenticated request to the endpoint."""
    from huggingface_hub import constants, get_token

    if constants.HF_HUB_OFFLINE:
        raise HubPushError("HF_HUB_OFFLINE is set: pushing needs the network (unset it to push)")
    token = get_token()
    if not token:
        raise HubPushError("no Hugging Face token: set HF_TOKEN or run `hf auth login` before pushing")
    url = f"{constants.ENDPOINT.rstrip('/')}/api/whoami-v2"
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            response.read()
    except urllib.error.HTTPError as e:
        if e.code in (401, 403):
            raise HubPushError(f"{constants.ENDPOINT} rejected the token (HTTP {e.code}): check HF_TOKEN") from e
        raise HubPushError(f"{constants.ENDPOINT} answered HTTP {e.code} to {url}") from e
    except (urllib.error.URLError, OSError) as e:
        raise HubPushError(f"cannot reach the Hub at {constants.ENDPOINT} ({e}); set HF_ENDPOINT or check the "
                           "network") from e
    return token


def _rule_parameters(rule: dict) -> dict:
    return {k: v for k, v in rule.items() if k != "model_content"}


def action_rule_sentence(rule: dict) -> str:
    """One phrase saying how ``action[t]`` was made: the recorded rule's own description."""
    from lerobot_precise_labels.labelling.rules import rule_from_record

    if not rule.get("type"):  # datasets labelled before the rule was recorded used the paper's rule
        return "the estimated pose at t+1"
    try:
        return rule_from_record(rule).describe()
    except (ValueError, TypeError, KeyError) as e:  # a rule this installation does not know
        return f"made by the action rule {rule.get('type')!r} ({e})"


def card_description(root: Path) -> str:
    """Markdown for the dataset card: how the labels were made and how good they are."""
    root = Path(root)
    sidecar = read_sidecar(root)
    lines = ["Made with lerobot-precise-labels (a LeRobot dataset plugin) from simulated demonstrations "
             "(robosuite/MuJoCo)."]
    if sidecar.labelled:
        lab = sidecar.labelling or {}
        lines += ["", "## How the actions were labelled",
                  f"- Method: {lab.get('method', 'estimated gripper poses')}.",
                  "- `observation.state[t]` is the estimated tool pose (position, 6D rotation) and opening at t; "
                  f"`action[t]` is {action_rule_sentence(lab.get('action_rule') or {})}, plus a gripper command read "
                  "off the estimated opening.",
                  f"- Action rule parameters: `{json.dumps(_rule_parameters(lab.get('action_rule') or {}))}`.",
                  f"- Source dataset: `{lab.get('source_dataset', '?')}`."]
    rig = sidecar.rig
    if rig:
        cams = rig.get("reconstruction_cameras", [])
        lines += [f"- Rig: {len(cams)} calibrated RGB-D cameras "
                  f"({', '.join(c['name'] for c in cams)}) at {rig.get('reconstruction_width_px')}x"
                  f"{rig.get('reconstruction_height_px')} px; policy views {', '.join(rig.get('policy_cameras', []))} "
                  f"at {rig.get('policy_width_px')}x{rig.get('policy_height_px')} px. Intrinsics and extrinsics are "
                  "in each camera feature's `info.calibration`."]
    if sidecar.task:
        arm = f"; demonstrating arm: {sidecar.robot} with the painted Panda gripper" if sidecar.robot else ""
        lines += [f"- Task: `{sidecar.task}` ({sidecar.instruction or ''}){arm}."]
    accuracy = root / ACCURACY_FILE
    if accuracy.exists():
        acc = json.loads(accuracy.read_text())
        lines += ["", "## Label accuracy (eval-labels, against the simulator's ground truth)", "",
                  "| quantity | median | p95 | max |", "|---|---|---|---|"]
        for key, label in (("position_error_mm", "position (mm)"), ("rotation_error_deg", "rotation (deg)"),
                           ("opening_error_mm", "opening (mm)")):
            s = acc.get(key) or {}
            lines.append(f"| {label} | {s.get('median')} | {s.get('p95')} | {s.get('max')} |")
        if "gripper_command_agreement" in acc:
            lines += ["", f"Gripper-command agreement: {acc['gripper_command_agreement']}; "
                          f"flagged frames: {acc.get('flagged_frames')}."]
    if sidecar.source_file:
        lines += ["", "## Source runs",
                  f"- `{Path(sidecar.source_file).name}` (sha256 `{sidecar.source_sha256 or '?'}`), "
                  f"simulator env `{sidecar.source_env_name or '?'}`, {sidecar.episodes or '?'} episodes, "
                  f"{sidecar.frames or '?'} frames, role {str(sidecar.role or '?').upper()}."]
    if sidecar.mix:
        m = sidecar.mix
        lines += ["", "## Mix", f"- {m.get('td_episodes')} TD + {m.get('hd_episodes')} HD episodes, seed {m.get('seed')}; "
                  "the source of every episode is listed in `meta/precise_labels.json`."]
    return "\n".join(lines)


def push_dataset(cfg: PushConfig) -> dict:
    if not (cfg.root / "meta" / "info.json").exists():
        raise FileNotFoundError(f"{cfg.root}: not a LeRobot dataset (no meta/info.json)")
    check_hub_access(cfg.timeout_s)
    from lerobot.datasets.lerobot_dataset import (
        LeRobotDataset,  # after the checks: a refusal comes in seconds
    )

    tags = ["lerobot-precise-labels", "robosuite", "simulation"]
    if read_sidecar(cfg.root).labelled:
        tags.append("estimated-actions")
    dataset = LeRobotDataset(cfg.repo_id, root=cfg.root)
    try:
        with card_validated_at_endpoint():
            dataset.push_to_hub(tags=tags, private=cfg.private, dataset_description=card_description(cfg.root))
    except Exception as e:  # noqa: BLE001 - re-raised with what is left where
        raise HubPushError(f"pushing {cfg.root} to {cfg.repo_id} failed ({type(e).__name__}: {e}); "
                           "the local dataset is complete and unchanged") from e
    return {"root": str(cfg.root), "repo_id": cfg.repo_id, "private": cfg.private, "tags": tags}
