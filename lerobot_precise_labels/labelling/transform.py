"""`lerobot-precise-labels label`: a converted dataset -> a new dataset with estimated labels.

Each episode is labelled from the dataset alone (RGB-D and calibration; never the simulator),
as shards of episodes on HF datatrove (``lerobot_precise_labels.scale``: ``workers`` local
processes, or Slurm), and its labels are saved under ``<output_root>.partial/labels/`` as
soon as it is done (``.npz``, written to a temporary name and renamed), so ``--resume=true``
continues an interrupted run at episode granularity. The new dataset is then written with
LeRobot's own dataset tools: ``observation.state``, ``action`` and ``audit.state_source`` are
replaced, per-frame quality columns ``label.*`` are added, statistics are recomputed, and
the result is moved to ``output_root`` only when complete.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.contract import (
    ACTION_DIM,
    ACTION_KEY,
    ACTION_NAMES,
    AUDIT_TRUE_STATE,
    LABEL_SUMMARY,
    RAW_STATE,
    SIDECAR,
    STATE_DIM,
    STATE_KEY,
    STATE_NAMES,
    STATE_SOURCE_CODES,
    DatasetLayoutError,
    Sidecar,
    check_environment_state,
    feature_names,
    read_sidecar,
    write_sidecar,
)
from lerobot_precise_labels.labelling.episode import (
    LabellerConfig,
    LabellingError,
    colour_report,
    dataset_camera_frames,
    estimates_from_states,
    label_episode,
    labels_from_estimates,
    labels_from_ground_truth,
)
from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
from lerobot_precise_labels.labelling.rules import RefinementPass
from lerobot_precise_labels.labelling.self_calibration import (
    SelfCalibrationResult,
    anchored,
    self_calibrate,
    world_anchor,
)
from lerobot_precise_labels.labelling.surface_agreement import SurfaceAgreementConfig
from lerobot_precise_labels.labelling.tracker import FrameEstimate
from lerobot_precise_labels.scale.config import LocalScale, ScaleConfig
from lerobot_precise_labels.scale.plan import EpisodePlan
from lerobot_precise_labels.scale.progress import counted
from lerobot_precise_labels.scale.staging import open_stage, publish, refuse_existing, releases_writer_lock


class SimulatedRig(Protocol):
    """What a simulated rig does to clean rendered views (sim/rig_model.py's ``RigModelConfig``):
    benchmarks and tests label simulated episodes as a real rig would see them by passing one to
    :func:`label_dataset`. A real recording needs none, so `label`'s flags do not carry it."""

    enabled: bool

    def degrader(self, stream: int) -> Callable[[list], list]: ...

    def to_record(self) -> dict: ...


def _seen(frames: Iterable[list], sensor: SimulatedRig | None, stream: int) -> Iterator[list]:
    """An episode's views as the simulated rig ``sensor`` sees them (as they are without one)."""
    if sensor is None or not sensor.enabled:
        yield from frames
        return
    degrade = sensor.degrader(stream)
    for views in frames:
        yield degrade(views)


# per-episode records of EpisodeLabels that are not one row per frame of the dataset's columns
EPISODE_RECORDS = ("camera_depth_offset_m", "colour_elsewhere_voxels", "tool_voxels", "colour_elsewhere_by_camera",
                   "tool_centre_m", "depth_disagreement", "surface_offset_m", "surface_disagreement")

QUALITY_FEATURES = {
    "label.fitness": ("float32", "fraction of the tool's points explained by the fitted model"),
    "label.rmse_m": ("float32", "RMS distance of the explained points to the model (m)"),
    "label.num_points": ("int64", "tool points fused from all cameras"),
    "label.reinitialised": ("int64", "1 if global registration ran on this frame"),
    "label.flagged": ("int64", "1 if no trustworthy fit: the label repeats the nearest good frame"),
}


@dataclass
class LabelConfig:
    """Estimate gripper poses and openings for every episode of a converted dataset."""

    input_root: Path = Path("data/lift_iiwa")  # a converted or lerobot-record dataset with depth (docs/dataset.md)
    output_root: Path = Path("data/lift_iiwa_labelled")  # the new labelled dataset (the input is never changed)
    repo_id: str | None = None  # default: <the input repo id's namespace>/<the output root's name>
    workers: int = 1  # episodes labelled at a time, one process each
    resume: bool = False  # continue an interrupted run on --output_root from its finished episodes
    # after the dataset is complete on disk, push it to the Hub as --repo_id (access is checked
    # before any labelling starts, so a missing token fails in seconds, not after the run)
    push_to_hub: bool = False
    private: bool = False  # with --push_to_hub: a private Hub dataset
    # labels from the simulator's ground truth (audit.true_state) with the same construction,
    # instead of estimates: the control that isolates the estimation error in experiments
    oracle: bool = False
    # a dataset already labelled from this same input: reuse its tracked poses, openings and
    # quality columns and apply this run's action rule, without tracking again (another rule's
    # labels in seconds instead of the tracking run's minutes). Every labeller setting that
    # affects tracking must equal the one recorded there; a difference is refused, not ignored.
    poses_from: Path | None = None
    labeller: LabellerConfig = field(default_factory=LabellerConfig)
    # a robot (e.g. "panda"): once labelled, every episode's tool poses are checked on that robot's
    # model in the dataset's task scene, as `check-robot` does (sim/robot_check.py), and written
    # with the labels: label.robot_* columns, a verdict per episode in the sidecar (robot_check)
    # and a picture per infeasible episode under meta/robot_check/
    check_robot: str | None = None
    # where the episode shards run: datatrove's local executor with --workers processes
    # (default), or a Slurm job array (see docs/scale.md)
    scale: ScaleConfig = field(default_factory=LocalScale)

    def __post_init__(self):
        self.input_root, self.output_root = Path(self.input_root), Path(self.output_root)
        self.poses_from = None if self.poses_from is None else Path(self.poses_from)
        if self.oracle and self.poses_from is not None:
            raise ValueError("--oracle=true and --poses_from are exclusive: the oracle's poses are the ground truth")
        require_at_least("--workers", self.workers, 1)
        if self.push_to_hub and not self.repo_id:
            raise ValueError("--push_to_hub=true needs --repo_id=user_or_org/name")
        if self.check_robot is not None:
            from lerobot_precise_labels.sim.robot_check import robosuite_robot_name

            try:
                robosuite_robot_name(self.check_robot)
            except KeyError as e:
                raise ValueError(f"--check_robot: {e.args[0]}") from None


def _open(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.io.local_dataset import DatasetFilesError, check_local_dataset

    try:
        info = check_local_dataset(root)  # missing or damaged files named here, never fetched from the Hub
    except DatasetFilesError as e:
        raise LabellingError(str(e)) from None
    try:
        check_environment_state(info.get("features", {}), root)
    except DatasetLayoutError as e:
        raise LabellingError(str(e)) from e
    sidecar = read_sidecar(root)
    repo_id = sidecar.repo_id or f"local/{root.name}"
    return LeRobotDataset(repo_id, root=root, depth_output_unit="m"), sidecar


_WORKER: dict = {}


# labeller settings applied after tracking (smoothers, action and gripper rules): --poses_from
# may change them; every other setting changes the tracked poses and must match
SETTINGS_AFTER_TRACKING = ("action", "gripper_open_margin_m", "gripper_motion_m", "opening_smoothing_frames",
                           "gripper_noise_multiple", "pose_smoothing")
SMOOTHING_SETTINGS = ("opening_smoothing_frames", "pose_smoothing")


def _episode_rows(dataset, episode: int) -> range:
    ep = dataset.meta.episodes[episode]
    return range(int(ep["dataset_from_index"]), int(ep["dataset_to_index"]))


def _reused_estimates(dataset, episode: int) -> tuple[list[FrameEstimate], np.ndarray]:
    """The per-frame estimates stored in a labelled dataset (its raw state, or its state when it
    was labelled before the smoothers existed, and its ``label.*`` columns), and its state."""
    rows = _episode_rows(dataset, episode)
    cols = dataset.hf_dataset.with_format("numpy")[rows.start:rows.stop]
    state = np.asarray(cols[STATE_KEY], dtype=np.float32)
    raw = np.asarray(cols[RAW_STATE] if RAW_STATE in cols else state, dtype=np.float64)
    quality = {k.split(".", 1)[1]: np.asarray(cols[k]).reshape(len(raw)) for k in QUALITY_FEATURES}
    return estimates_from_states(raw, quality), state


def _label_one(job: tuple[str, int, dict, str, bool, dict | None, str | None, bool, SimulatedRig | None]) -> int:
    root, episode, labeller_dict, out_file, oracle, calibration, poses_from, same_smoothing, sensor = job
    labeller = _labeller_from_dict(labeller_dict)
    if poses_from is not None:  # another dataset's tracked poses: no tracking
        if _WORKER.get("poses_from") != poses_from:
            _WORKER.update(poses_from=poses_from, poses_dataset=_open(Path(poses_from))[0])
        estimates, state = _reused_estimates(_WORKER["poses_dataset"], episode)
        labels = labels_from_estimates(estimates, labeller)
        if same_smoothing:  # the stored state as it is (recomputing it moves float32 by an ulp)
            labels.state = state
    else:
        if _WORKER.get("root") != root:
            _WORKER.update(root=root, dataset=_open(Path(root))[0])
        dataset = _WORKER["dataset"]
        if oracle:
            rows = _episode_rows(dataset, episode)
            true_state = np.asarray(dataset.hf_dataset.with_format("numpy")[AUDIT_TRUE_STATE][rows.start:rows.stop])
            labels = labels_from_ground_truth(true_state, labeller)
        else:
            corrections = SelfCalibrationResult.from_record(calibration).corrections if calibration else None
            labels = label_episode(counted(_seen(dataset_camera_frames(dataset, episode), sensor, episode)),
                                   labeller, episode_name=f"{root}: episode {episode}", corrections=corrections)
    tmp = out_file + ".tmp.npz"
    np.savez(tmp, **asdict(labels))
    os.replace(tmp, out_file)
    return episode


def _labeller_from_dict(d: dict) -> LabellerConfig:
    return LabellerConfig.from_record(d)


class LabellingPlan(EpisodePlan):
    """Everything decided before any episode is labelled: one label file per episode.

    Shared by an executor's tasks (`lerobot_precise_labels.scale`): a task labels some episodes
    with :meth:`process` (``scale/plan.py``); :meth:`finish` writes the labelled dataset once
    every file exists. Picklable (it holds paths and configs, not the open dataset).
    """

    stage = "label"

    def __init__(self, cfg: LabelConfig, out: Path, partial: Path, run_id: str, labeller: LabellerConfig,
                 episode_frames: list[int], repo_id: str, sidecar: Sidecar, calibration: dict | None = None,
                 sensor: SimulatedRig | None = None):
        self.cfg, self.out, self.partial, self.run_id, self.labeller = cfg, out, partial, run_id, labeller
        self.sensor = sensor
        self.calibration, self.source = calibration, cfg.input_root  # calibration: SelfCalibrationResult record, or None
        self.episode_lengths, self.repo_id, self.sidecar = list(episode_frames), repo_id, sidecar
        self.outputs = [partial / "labels" / f"episode_{e:06d}.npz" for e in range(len(episode_frames))]
        self.same_smoothing = False  # --poses_from with the source's smoothers: its state is reused as it is

    def run_episode(self, episode: int) -> None:
        poses_from = None if self.cfg.poses_from is None else str(self.cfg.poses_from)
        _label_one((str(self.cfg.input_root), episode, self.labeller.to_record(), str(self.outputs[episode]),
                    self.cfg.oracle, self.calibration, poses_from, self.same_smoothing, self.sensor))

    def release(self) -> None:
        _WORKER.clear()

    def finish(self) -> dict:
        """Write the labelled dataset from the label files and move it into place."""
        from lerobot.datasets.dataset_tools import add_features, recompute_stats, remove_feature

        cfg, partial, repo_id = self.cfg, self.partial, self.repo_id
        if missing := self.missing():
            raise RuntimeError(f"cannot write {self.out}: episodes {missing} have no labels")
        refuse_existing(self.out)
        for stale in ("stage", "dataset"):
            shutil.rmtree(partial / stale, ignore_errors=True)
        dataset, _ = _open(cfg.input_root)
        per_episode = [dict(np.load(f)) for f in self.outputs]
        # refinement: per pass; the camera offsets: per camera and frame, summarised per episode
        per_frame = [k for k in per_episode[0] if k not in ("refinement", *EPISODE_RECORDS)]
        cat = {k: np.concatenate([p[k] for p in per_episode]) for k in per_frame}
        n = len(cat["state"])
        if n != dataset.meta.total_frames:
            raise RuntimeError(f"labels cover {n} frames, the dataset has {dataset.meta.total_frames}")
        # a dataset recorded elsewhere (lerobot-record) may hold none of these, or a robot's state
        replaced = [k for k in (STATE_KEY, ACTION_KEY, "audit.state_source") if k in dataset.meta.features]
        stage = (remove_feature(dataset, replaced, output_dir=partial / "stage", repo_id=repo_id) if replaced
                 else dataset)
        one = {"shape": (1,), "names": None}
        new = {
            STATE_KEY: (cat["state"].astype(np.float32), {"dtype": "float32", "shape": (STATE_DIM,), "names": STATE_NAMES}),
            ACTION_KEY: (cat["action"].astype(np.float32), {"dtype": "float32", "shape": (ACTION_DIM,), "names": ACTION_NAMES}),
            "audit.state_source": (np.full((n, 1), STATE_SOURCE_CODES["ground_truth_placeholder" if cfg.oracle
                                                                      else "estimated"], dtype=np.int64),
                                   {"dtype": "int64", **one, "info": {"codes": dict(STATE_SOURCE_CODES)}}),
        }
        for key, (dtype, doc) in QUALITY_FEATURES.items():
            column = key.split(".", 1)[1]
            values = cat[column].astype(np.float32 if dtype == "float32" else np.int64).reshape(n, 1)
            new[key] = (values, {"dtype": dtype, **one, "info": {"doc": doc}})
        new[RAW_STATE] = (cat["raw_state"].astype(np.float32),
                          {"dtype": "float32", "shape": (STATE_DIM,), "names": STATE_NAMES,
                           "info": {"doc": "the tracker's pose + opening before the temporal smoothers"}})
        robot_check = None
        if cfg.check_robot is not None:
            from lerobot_precise_labels.sim.robot_check import (
                ROBOT_CHECK_KEY,
                RobotCheckConfig,
                check_states,
                robot_features,
            )

            episode = np.repeat(np.arange(len(per_episode)), [len(p["state"]) for p in per_episode])
            columns, robot_check = check_states(cat["state"], episode, float(dataset.meta.fps), self.sidecar.task,
                                                RobotCheckConfig(robot=cfg.check_robot), partial / "robot_plots")
            new.update(robot_features(columns))
            self.sidecar.extra[ROBOT_CHECK_KEY] = robot_check
        labelled = add_features(stage, new, output_dir=partial / "dataset", repo_id=repo_id)
        recompute_stats(labelled)
        shutil.rmtree(partial / "stage", ignore_errors=True)

        from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

        cameras = list(dataset_cameras(dataset.meta.features))  # the order of the views and their offsets
        if (partial / "robot_plots").exists():
            (partial / "robot_plots").rename(partial / "dataset" / "meta" / "robot_check")
        summary = episode_summary(per_episode, cameras, self.labeller.surface_agreement.max_offset_m)
        (partial / "dataset" / LABEL_SUMMARY).write_text(json.dumps(summary, indent=1))
        disagreeing = depth_disagreement(summary, self.labeller.depth_agreement.max_camera_offset_m)
        write_sidecar(partial / "dataset", self.sidecar)
        publish(partial / "dataset", self.out, partial)
        result = {"output_root": str(self.out), "repo_id": repo_id, "episodes": self.num_episodes, "frames": n,
                  "flagged_frames": int(cat["flagged"].sum()), "reinitialised_frames": int(cat["reinitialised"].sum())}
        import sys

        if disagreeing:
            result["camera_depth_disagreement_mm"] = disagreeing
            print(f"label: {depth_disagreement_text(disagreeing)}", file=sys.stderr)
        if robot_check is not None:
            from lerobot_precise_labels.sim.robot_check import robot_check_summary

            result["robot_check"] = robot_check_summary(robot_check)
            print(f"label: {robot_check_text(robot_check)}", file=sys.stderr)
        if surface := surface_disagreement(summary):
            result["surface_disagreement_mm"] = surface
            print(f"label: {surface_disagreement_text(surface, self.labeller.surface_agreement.max_offset_m)}",
                  file=sys.stderr)
        if colour := {str(row["episode_index"]): row["colour_elsewhere"] for row in summary if "colour_elsewhere" in row}:
            result["colour_elsewhere"] = colour
            for said in colour.values():
                print(f"label: {said['text']}", file=sys.stderr)
        if cfg.push_to_hub:
            from lerobot_precise_labels.hub import PushConfig, push_dataset

            result["pushed"] = push_dataset(PushConfig(root=self.out, repo_id=repo_id, private=cfg.private))
        return result


def depth_disagreement(summary: list[dict], max_offset_m: float) -> dict[str, dict[int, float]]:
    """Cameras whose median depth offset in an episode exceeds ``max_offset_m``: camera -> episode -> mm."""
    out: dict[str, dict[int, float]] = {}
    for row in summary:
        for cam, mm in (row.get("camera_depth_offset_median_mm") or {}).items():
            if mm is not None and abs(mm) > max_offset_m * 1000:
                out.setdefault(cam, {})[row["episode_index"]] = mm
    return out


def depth_disagreement_text(disagreeing: dict[str, dict[int, float]]) -> str:
    """What `label` tells the user of cameras that see the tool nearer or farther than the fits."""
    parts = []
    for cam, episodes in disagreeing.items():
        values = np.array(list(episodes.values()))
        parts.append(f"camera {cam}'s depth disagrees with the other cameras by {np.median(values):+.1f} mm "
                     f"(median over {len(values)} episode(s), e.g. episode {next(iter(episodes))})")
    return ("; ".join(parts) + ". Its frames beyond the bound are flagged; enable self-calibration "
            "(--labeller.self_calibration.enabled=true) or recalibrate that camera (docs/real_rig.md)")


def robot_check_text(record: dict) -> str:
    """What `label --check_robot` tells the user."""
    from lerobot_precise_labels.sim.robot_check import robot_check_summary

    s = robot_check_summary(record)
    text = f"{s['feasible_episodes']} of {s['episodes']} episodes are feasible for the {s['robot']}"
    if s["infeasible"]:
        shown = list(s["infeasible"].items())[:5]
        text += "; infeasible: " + "; ".join(f"episode {e} from frame {v['first_frame']} ({', '.join(v['why'])})"
                                             for e, v in shown)
        if len(s["infeasible"]) > len(shown):
            text += f"; and {len(s['infeasible']) - len(shown)} more"
        text += (" (label.robot_* columns, meta/robot_check/ pictures; `mix --hd_robot_feasible=true` leaves them "
                 "out; docs/robot_check.md)")
    return text


def surface_disagreement(summary: list[dict]) -> dict[str, dict[int, float]]:
    """Cameras that put the table elsewhere than the others in an episode whose frames were
    flagged for it: camera -> episode -> mm."""
    out: dict[str, dict[int, float]] = {}
    for row in summary:
        if row.get("surface_disagreement"):
            for cam in row["surface_disagreement"]:
                out.setdefault(cam, {})[row["episode_index"]] = row["surface_offset_mm"][cam]
    return out


def surface_disagreement_text(disagreeing: dict[str, dict[int, float]], max_offset_m: float) -> str:
    """What `label` tells the user of cameras that see the table where the others do not."""
    parts = []
    for cam, episodes in disagreeing.items():
        values = np.array(list(episodes.values()))
        parts.append(f"camera {cam} puts the table {np.median(values):+.1f} mm off the other cameras' plane "
                     f"(median over {len(values)} episode(s), e.g. episode {next(iter(episodes))})")
    return ("; ".join(parts) + f": beyond {1000 * max_offset_m:.1f} mm its depth scale or extrinsics are off by "
            "enough to move the labels by millimetres, so every frame of those episodes is flagged. Enable "
            "self-calibration (--labeller.self_calibration.enabled=true) or recalibrate that camera "
            "(docs/real_rig.md)")


def plan_labelling(cfg: LabelConfig, sensor: SimulatedRig | None = None) -> LabellingPlan:
    """Check the input and the Hub access, prepare ``<output_root>.partial/``, list the episodes
    (``sensor``: see :func:`label_dataset`)."""
    out = cfg.output_root
    refuse_existing(out)
    if cfg.push_to_hub:
        from lerobot_precise_labels.hub import PushConfig, check_hub_access

        PushConfig(root=out, repo_id=cfg.repo_id)  # validates the repo id
        check_hub_access()
    dataset, sidecar = _open(cfg.input_root)
    already = sorted(k for k in QUALITY_FEATURES if k in dataset.meta.features)
    if sidecar.labelled or already:
        # refused here, not after tracking every episode (LeRobot refuses the columns at the end)
        raise LabellingError(
            f"{cfg.input_root}: already labelled (meta/precise_labels.json labelled={sidecar.labelled}"
            f"{', columns ' + ', '.join(already) if already else ''}): label the unlabelled dataset it was made "
            f"from; for another action rule on the same poses, pass that dataset as --input_root and this one as "
            f"--poses_from={cfg.input_root}")
    if cfg.check_robot is not None:
        from lerobot_precise_labels.sim.task_facts import task_facts

        # the scene places the robot's base; known before any tracking, not after it
        try:
            task_facts(sidecar.task or "")
        except KeyError:
            raise LabellingError(f"{cfg.input_root}: --check_robot={cfg.check_robot} needs the dataset's task (its "
                                 f"scene places the robot's base); meta/precise_labels.json records "
                                 f"task={sidecar.task!r}. Label without it and run `check-robot --task=...` on the "
                                 "result") from None
    labeller = cfg.labeller
    anchor_ds = None
    recorded = sidecar.recorded_tool_rgba
    if labeller.tool_rgba is None:  # the colour the demonstration was painted with is the default
        labeller.tool_rgba = tuple(recorded) if recorded is not None else labeller.resolved_tool_rgba
        source = "recorded with the dataset" if recorded is not None else "the default paint"
    else:
        source = "--labeller.tool_rgba"
        if recorded is not None and tuple(recorded) != tuple(labeller.tool_rgba):
            source += f"; the dataset records rgba={tuple(recorded)}"
    import sys

    print(f"label: tool colour rgba={tuple(labeller.tool_rgba)} ({source})", file=sys.stderr)
    if labeller.self_calibration.enabled is None:  # resolved into a new config: the user's stays as given
        auto = AUDIT_TRUE_STATE not in dataset.meta.features and not cfg.oracle and cfg.poses_from is None
        labeller = replace(labeller, self_calibration=replace(labeller.self_calibration, enabled=auto))
        if auto:
            print("label: self-calibration on (a recording without ground truth; "
                  "--labeller.self_calibration.enabled=false turns it off)", file=sys.stderr)
    if cfg.oracle:
        if AUDIT_TRUE_STATE not in dataset.meta.features:
            raise LabellingError(f"{cfg.input_root}: --oracle=true needs the ground truth column {AUDIT_TRUE_STATE}")
    elif cfg.poses_from is None:
        next(dataset_camera_frames(dataset, 0, [0]))  # fail fast: depth, calibration, units
        if labeller.self_calibration.enabled and labeller.self_calibration.anchor_root is not None:
            anchor_ds = _anchor_dataset(dataset, labeller)  # a wrong anchor fails before any output exists
    frames = [len(_episode_rows(dataset, e)) for e in range(dataset.meta.total_episodes)]
    reused = _check_poses_from(cfg, labeller, frames) if cfg.poses_from is not None else None
    job_record = {"input_root": str(cfg.input_root.resolve()), "labeller": labeller.to_record(), "oracle": cfg.oracle}
    if sensor is not None and sensor.enabled:
        job_record["simulated_sensor"] = sensor.to_record()
    if cfg.poses_from is not None:
        job_record["poses_from"] = str(cfg.poses_from.resolve())
    partial, run_id = open_stage(out, job_record, cfg.resume, what="labelling run", subdirs=("labels",),
                                 mismatch="another input or labeller configuration")
    # the dataset is named after where it is written, as LeRobot names a local dataset after its root
    repo_id = cfg.repo_id or f"{dataset.repo_id.split('/')[0] if '/' in dataset.repo_id else 'local'}/{out.name}"
    calibration = None
    if reused is not None:  # the poses were tracked with that run's calibration
        calibration = reused.get("self_calibration")
    elif labeller.self_calibration.enabled and not cfg.oracle:
        saved = partial / "self_calibration.json"  # computed once; a resumed run reuses it
        if saved.exists():
            calibration = json.loads(saved.read_text())
        else:
            calibration = calibrate_from_tool(dataset, labeller, frames, anchor=anchor_ds, sensor=sensor)
            saved.write_text(json.dumps(calibration, indent=1))
    labelling = {"method": ("ground truth (oracle control: the simulator's tool states, same label "
                                            "construction)") if cfg.oracle else
                                           ("colour segmentation, articulated scene->model point-to-plane ICP "
                                            "(pose + opening), FPFH+RANSAC re-initialisation"), "oracle": cfg.oracle,
                                 "labeller": labeller.to_record(),
                                 "action_rule": labeller.action.to_record(), "source_dataset": str(cfg.input_root.resolve())}
    if calibration is not None:
        labelling["self_calibration"] = calibration
    if "simulated_sensor" in job_record:  # the views were degraded as a real rig's would be
        labelling["simulated_sensor"] = job_record["simulated_sensor"]
    if reused is not None:
        labelling["method"] = reused.get("method", labelling["method"])
        labelling["poses_from"] = str(cfg.poses_from.resolve())
        if "simulated_sensor" in reused:  # the reused poses were tracked through that simulated rig
            labelling["simulated_sensor"] = reused["simulated_sensor"]
    new_sidecar = replace(sidecar, labelled=True, repo_id=repo_id, labelling=labelling)
    plan = LabellingPlan(cfg, out, partial, run_id, labeller, frames, repo_id, new_sidecar, calibration,
                         sensor if "simulated_sensor" in job_record else None)
    if reused is not None:
        theirs = LabellerConfig.from_record(reused["labeller"])
        plan.same_smoothing = bool(reused.get("has_raw_state")) and all(
            getattr(theirs, k) == getattr(labeller, k) for k in SMOOTHING_SETTINGS)
    return plan


def _flat_settings(record: dict, prefix: str = "") -> dict:
    """{"tracker.icp.max_iterations": 30, ...}: nested settings as dotted flag names (JSON values)."""
    flat = {}
    for key, value in json.loads(json.dumps(record)).items():
        if isinstance(value, dict):
            flat.update(_flat_settings(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _check_poses_from(cfg: LabelConfig, labeller: LabellerConfig, frames: list[int]) -> dict:
    """Refuse a ``--poses_from`` dataset that was not labelled from this input with these tracking
    settings; returns its ``labelling`` record."""
    src = cfg.poses_from
    if not (src / "meta" / "info.json").exists():
        raise LabellingError(f"--poses_from={src}: not a LeRobot dataset (no meta/info.json)")
    sidecar = read_sidecar(src)
    record = sidecar.labelling
    if not sidecar.labelled or not record:
        raise LabellingError(f"--poses_from={src}: not a dataset written by `label` (no labelling record in {SIDECAR})")
    if record.get("oracle"):
        raise LabellingError(f"--poses_from={src}: its poses are the oracle's ground truth, not estimates")
    if Path(record.get("source_dataset", "")).resolve() != cfg.input_root.resolve():
        raise LabellingError(f"--poses_from={src} was labelled from {record.get('source_dataset')}, "
                             f"not from --input_root={cfg.input_root}")
    # read back through the config, so a record of an older layout (e.g. the flat tracker settings)
    # compares by value
    stored = LabellerConfig.from_record(record["labeller"]).to_record()
    theirs = _flat_settings({k: v for k, v in stored.items() if k not in SETTINGS_AFTER_TRACKING})
    ours = _flat_settings({k: v for k, v in labeller.to_record().items() if k not in SETTINGS_AFTER_TRACKING})
    if differ := sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k)):
        shown = ", ".join(f"--labeller.{k}={theirs.get(k)} (this run: {ours.get(k)})" for k in differ)
        raise LabellingError(f"--poses_from={src} was tracked with other labeller settings: {shown}; "
                             "pass the same ones or label without --poses_from")
    info = json.loads((src / "meta" / "info.json").read_text())
    if info.get("total_frames") != sum(frames) or info.get("total_episodes") != len(frames):
        raise LabellingError(f"--poses_from={src} has {info.get('total_episodes')} episodes / "
                             f"{info.get('total_frames')} frames; the input has {len(frames)} / {sum(frames)}")
    return {**record, "has_raw_state": RAW_STATE in info.get("features", {})}


SELF_CALIBRATION_RUN_FRAMES = 30  # consecutive frames per sampled run: the tracker follows the tool within a run


def self_calibration_sample(episode_frames: list[int], max_frames: int) -> list[tuple[int, range]]:
    """Runs of consecutive frames spread evenly over the episodes and over each episode's length."""
    runs = max(1, max_frames // SELF_CALIBRATION_RUN_FRAMES)
    out = []
    for k in range(runs):
        e = (k * len(episode_frames)) // runs
        length = min(SELF_CALIBRATION_RUN_FRAMES, episode_frames[e])
        where = ((k + 0.5) * 0.6180339887) % 1.0  # golden-ratio offsets: runs cover every phase of the task
        start = int((episode_frames[e] - length) * where)
        out.append((e, range(start, start + length)))
    return out


def calibrate_from_tool(dataset, labeller: LabellerConfig, episode_frames: list[int],
                        show_progress: bool = True, anchor=None, sensor: SimulatedRig | None = None) -> dict:
    """Self-calibration (labelling/self_calibration.py) on a sample of the dataset's frames;
    ``anchor``: the checked ``self_calibration.anchor_root`` dataset (opened here when not given);
    ``sensor``: see :func:`label_dataset`."""
    from tqdm import tqdm

    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

    cams = list(dataset_cameras(dataset.meta.features))
    anchor_ds = anchor
    if anchor_ds is None and labeller.self_calibration.anchor_root is not None:
        anchor_ds = _anchor_dataset(dataset, labeller)
    sample = self_calibration_sample(episode_frames, labeller.self_calibration.max_frames)
    frames, stored = [], None
    with tqdm(total=sum(len(r) for _, r in sample), desc="self-calibration: read frames", unit="frame",
              disable=not show_progress) as bar:
        for e, rows in sample:
            for views in _seen(dataset_camera_frames(dataset, e, rows), sensor, e):
                stored = stored or [v.camera_to_world for v in views]
                frames.append(views)
                bar.update()
            frames.append(None)  # a break between runs
    model = panda_gripper_model(labeller.model_spacing_m)
    result = self_calibrate(frames, model, labeller.colour_range(),
                            erode_px=labeller.erode_px, tracker=labeller.tracker, points=labeller.points,
                            cfg=labeller.self_calibration,
                            show_progress=show_progress)
    if anchor_ds is not None:
        anchor = _world_anchor(anchor_ds, labeller, model, result.corrections, show_progress, sensor)
        result = replace(result, corrections=anchored(result.corrections, anchor),
                         anchor=anchor.to_record(labeller.self_calibration.anchor_root))
    return result.to_record(stored, cams)


# the anchor recording's per-frame sensor noise: streams of their own, apart from the labelled
# dataset's episodes (a simulated rig's per-camera errors depend on the camera only: the same rig)
ANCHOR_NOISE_STREAM = 1_000_000


def _anchor_where(labeller: LabellerConfig) -> str:
    return f"--labeller.self_calibration.anchor_root={labeller.self_calibration.anchor_root}"


def _anchor_dataset(dataset, labeller: LabellerConfig):
    """``self_calibration.anchor_root`` opened and checked before any tracking: a recording of the
    robot holding the tool (its state is the robot's), on the same cameras and stored calibration."""
    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

    root = Path(labeller.self_calibration.anchor_root)
    where = _anchor_where(labeller)
    if not (root / "meta" / "info.json").exists():
        raise LabellingError(f"{where}: not a LeRobot dataset (no meta/info.json)")
    try:
        anchor, sidecar = _open(root)
    except LabellingError as e:
        raise LabellingError(f"{where}: {e}") from e
    if sidecar.role == "hd" or sidecar.labelled:
        raise LabellingError(f"{where}: its {STATE_KEY} is {'an estimate' if sidecar.labelled else 'not measured'} "
                             f"(role {sidecar.role!r}{', labelled' if sidecar.labelled else ''}); the anchor needs a "
                             "recording with the robot holding the tool, whose state is the robot's kinematics")
    names = feature_names(anchor.meta.features.get(STATE_KEY) or {})
    joints = labeller.self_calibration.anchor_robot
    if joints is not None:
        shape = tuple((anchor.meta.features.get(STATE_KEY) or {}).get("shape", ()))
        if len(shape) != 1 or shape[0] < 7:
            raise LabellingError(f"{where}: {STATE_KEY} has shape {shape}; with --labeller.self_calibration."
                                 f"anchor_robot={joints} it must hold the robot's 7 arm joints first (rad)")
    elif names != list(STATE_NAMES):
        raise LabellingError(f"{where}: {STATE_KEY} is named {names}, expected the tool pose {STATE_NAMES} "
                             "(position, 6D rotation, opening) in the rig's world frame, or the robot's joints "
                             "with --labeller.self_calibration.anchor_robot=<robot>")
    ours, theirs = dataset_cameras(dataset.meta.features), dataset_cameras(anchor.meta.features)
    if list(ours) != list(theirs):  # per-camera corrections go by position
        raise LabellingError(f"{where}: cameras {list(theirs)}, the labelled dataset has {list(ours)}: "
                             "the anchor must be recorded on the same rig (the same cameras, in the same order)")
    for cam, (rgb, _) in ours.items():
        mine, other = dataset.meta.features[rgb]["info"]["calibration"], anchor.meta.features[rgb]["info"]["calibration"]
        for key in ("K", "camera_to_world"):
            if not np.allclose(np.asarray(mine.get(key)), np.asarray(other.get(key)), atol=1e-9):
                raise LabellingError(f"{where}: camera {cam!r} has another stored calibration ({key}) than the "
                                     "labelled dataset's; the anchor must be recorded on the same calibrated rig")
    return anchor


def _world_anchor(anchor, labeller: LabellerConfig, model, corrections, show_progress: bool,
                  sensor: SimulatedRig | None = None):
    """Track the tool in the anchor dataset (:func:`_anchor_dataset`) through the refined cameras
    and fit the world motion onto the robot's tool poses (self_calibration.world_anchor)."""
    from tqdm import tqdm

    from lerobot_precise_labels.geometry import pose_matrices

    table = anchor.hf_dataset.with_format("numpy")
    to_poses = pose_matrices
    if labeller.self_calibration.anchor_robot is not None:
        # the robot's kinematics: the one labelling step that needs the simulator's robot model
        from lerobot_precise_labels.sim.robot_check import ForwardKinematics

        fk = ForwardKinematics(labeller.self_calibration.anchor_robot, read_sidecar(anchor.root).task)
        to_poses = fk.tool_poses
    counts = [len(_episode_rows(anchor, e)) for e in range(anchor.meta.total_episodes)]
    sample = self_calibration_sample(counts, labeller.self_calibration.anchor_max_frames)
    frames, poses = [], []
    with tqdm(total=sum(len(r) for _, r in sample), desc="self-calibration: anchor", unit="frame",
              disable=not show_progress) as bar:
        for e, rows in sample:
            first = _episode_rows(anchor, e).start
            state = np.asarray(table[first + rows.start:first + rows.stop][STATE_KEY], dtype=np.float64)
            seen = _seen(dataset_camera_frames(anchor, e, rows), sensor, ANCHOR_NOISE_STREAM + e)
            for views, T in zip(seen, to_poses(state), strict=True):
                frames.append(views)
                poses.append(T)
                bar.update()
            frames.append(None)
            poses.append(None)
    try:
        return world_anchor(frames, poses, model, labeller.colour_range(), corrections, erode_px=labeller.erode_px,
                            tracker=labeller.tracker, points=labeller.points, cfg=labeller.self_calibration)
    except ValueError as e:
        raise LabellingError(f"{_anchor_where(labeller)}: {e}") from e


@releases_writer_lock(lambda cfg: cfg.output_root)
def label_dataset(cfg: LabelConfig, show_progress: bool = True, sensor: SimulatedRig | None = None) -> dict:
    """Label every episode (shards of episodes on the configured executor), then write the dataset.

    Local executor (default): returns the labelled dataset's summary. ``--scale.type=slurm``:
    returns what was submitted; the dataset is written by the last Slurm job. ``sensor`` (Python
    only: benchmarks and tests): a simulated rig (``sim.rig_model.RigModelConfig``) through which
    clean simulated views are seen before labelling; the labelling record keeps it as
    ``simulated_sensor``.
    """
    from lerobot_precise_labels.scale.executors import execute

    return execute(plan_labelling(cfg, sensor), cfg.scale, workers=cfg.workers, show_progress=show_progress)


def episode_summary(per_episode: list[dict], cameras: list[str] | None = None,
                    max_surface_offset_m: float = SurfaceAgreementConfig.max_offset_m) -> list[dict]:
    """Per episode: tracking quality, each camera's median depth offset against the fits
    (labelling/identity.py) with the frames flagged because the cameras disagree, and for a rule
    that refines its actions on the simulated arm (``ilc``) the arm's tracking error after each
    pass (the first: before any update)."""
    summary = []
    for i, p in enumerate(per_episode):
        row = {"episode_index": i, "frames": int(len(p["state"])), "flagged_frames": int(p["flagged"].sum()),
               "reinitialised_frames": int(p["reinitialised"].sum()),
               "median_fitness": float(np.median(p["fitness"])), "median_rmse_mm": float(np.median(p["rmse_m"]) * 1000),
               "min_tool_points": int(p["num_points"].min())}
        offsets = np.asarray(p.get("camera_depth_offset_m", np.zeros((0, 0))), dtype=np.float64)
        if offsets.ndim == 2 and offsets.size:
            names = cameras if cameras and len(cameras) == offsets.shape[1] else [str(c) for c in range(offsets.shape[1])]
            row["camera_depth_offset_median_mm"] = {
                name: (round(float(np.median(col[np.isfinite(col)])) * 1000, 2) if np.isfinite(col).any() else None)
                for name, col in zip(names, offsets.T, strict=True)}
            row["depth_disagreement_frames"] = int(np.asarray(p.get("depth_disagreement", [])).sum())
        surface = np.asarray(p.get("surface_offset_m", np.zeros(0)), dtype=np.float64)
        if surface.size:
            names = cameras if cameras and len(cameras) == surface.size else [str(c) for c in range(surface.size)]
            row["surface_offset_mm"] = {name: (round(float(o) * 1000, 2) if np.isfinite(o) else None)
                                        for name, o in zip(names, surface, strict=True)}
            if np.asarray(p.get("surface_disagreement", [])).any():
                row["surface_disagreement"] = [name for name, o in row["surface_offset_mm"].items()
                                               if o is not None and abs(o) > 1000 * max_surface_offset_m]
        colour = colour_report(p)
        if colour.suspicious:
            row["colour_elsewhere"] = {"frames": colour.frames, "cameras": [cameras[c] if cameras and c < len(cameras)
                                                                            else str(c) for c in colour.cameras],
                                       "largest_voxels": colour.largest_voxels, "static": colour.static,
                                       "text": colour.text(f"episode {i}", cameras)}
        if len(p.get("refinement", ())):
            row["action_refinement_passes"] = [asdict(RefinementPass.from_row(r)) for r in p["refinement"]]
        summary.append(row)
    return summary
