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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.contract import (
    ACTION_DIM,
    ACTION_KEY,
    ACTION_NAMES,
    AUDIT_TRUE_STATE,
    LABEL_SUMMARY,
    QUALITY_FEATURES,
    RAW_STATE,
    STATE_DIM,
    STATE_KEY,
    STATE_NAMES,
    STATE_SOURCE_CODES,
    Sidecar,
    write_sidecar,
)
from lerobot_precise_labels.labelling.colour_scan import ColourScanConfig, scan_colour
from lerobot_precise_labels.labelling.dataset_io import SimulatedRig, episode_rows, open_dataset, seen_through
from lerobot_precise_labels.labelling.episode import (
    LabellerConfig,
    LabellingError,
    dataset_camera_frames,
    label_episode,
    labels_from_estimates,
    labels_from_ground_truth,
)
from lerobot_precise_labels.labelling.poses_from import SMOOTHING_SETTINGS, check_poses_from, reused_estimates
from lerobot_precise_labels.labelling.rig_correction import anchor_dataset, calibrate_from_tool
from lerobot_precise_labels.labelling.run_summary import (
    depth_disagreement,
    depth_disagreement_text,
    episode_summary,
    robot_check_text,
    surface_disagreement,
    surface_disagreement_text,
)
from lerobot_precise_labels.labelling.self_calibration import SelfCalibrationResult
from lerobot_precise_labels.scale.config import LocalScale, ScaleConfig
from lerobot_precise_labels.scale.plan import EpisodePlan
from lerobot_precise_labels.scale.progress import counted
from lerobot_precise_labels.scale.staging import open_stage, publish, refuse_existing, releases_writer_lock

# per-episode records of EpisodeLabels that are not one row per frame of the dataset's columns
EPISODE_RECORDS = ("camera_depth_offset_m", "colour_elsewhere_voxels", "tool_voxels", "colour_elsewhere_by_camera",
                   "tool_centre_m", "depth_disagreement", "surface_offset_m", "surface_disagreement")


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
    # before tracking, a few frames of a few episodes are segmented: a colour found nowhere is
    # refused, and a second object of the tool's colour or a cluster that never moves is said
    # (labelling/colour_scan.py)
    colour_scan: ColourScanConfig = field(default_factory=ColourScanConfig)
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

            if str(self.check_robot).lower().endswith(".xml"):
                raise ValueError(f"--check_robot={self.check_robot}: label checks a robosuite arm by name; a robot's "
                                 "own MJCF file needs its tool site and joint limits: label, then run `check-robot "
                                 f"--check.robot={self.check_robot} --check.tool_site=... "
                                 "--check.velocity_limits_rad_s=[...]` on the result")
            try:
                robosuite_robot_name(self.check_robot)
            except KeyError as e:
                raise ValueError(f"--check_robot: {e.args[0]}") from None


_WORKER: dict = {}


def _label_one(job: tuple[str, int, dict, str, bool, dict | None, str | None, bool, SimulatedRig | None]) -> int:
    root, episode, labeller_dict, out_file, oracle, calibration, poses_from, same_smoothing, sensor = job
    labeller = _labeller_from_dict(labeller_dict)
    if poses_from is not None:  # another dataset's tracked poses: no tracking
        if _WORKER.get("poses_from") != poses_from:
            _WORKER.update(poses_from=poses_from, poses_dataset=open_dataset(Path(poses_from))[0])
        estimates, state = reused_estimates(_WORKER["poses_dataset"], episode)
        labels = labels_from_estimates(estimates, labeller)
        if same_smoothing:  # the stored state as it is (recomputing it moves float32 by an ulp)
            labels.state = state
    else:
        if _WORKER.get("root") != root:
            _WORKER.update(root=root, dataset=open_dataset(Path(root))[0])
        dataset = _WORKER["dataset"]
        if oracle:
            rows = episode_rows(dataset, episode)
            true_state = np.asarray(dataset.hf_dataset.with_format("numpy")[AUDIT_TRUE_STATE][rows.start:rows.stop])
            labels = labels_from_ground_truth(true_state, labeller)
        else:
            corrections = SelfCalibrationResult.from_record(calibration).corrections if calibration else None
            labels = label_episode(counted(seen_through(dataset_camera_frames(dataset, episode), sensor, episode)),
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
        dataset, _ = open_dataset(cfg.input_root)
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


def plan_labelling(cfg: LabelConfig, sensor: SimulatedRig | None = None) -> LabellingPlan:
    """Check the input and the Hub access, prepare ``<output_root>.partial/``, list the episodes
    (``sensor``: see :func:`label_dataset`)."""
    out = cfg.output_root
    refuse_existing(out)
    if cfg.push_to_hub:
        from lerobot_precise_labels.hub import PushConfig, check_hub_access

        PushConfig(root=out, repo_id=cfg.repo_id)  # validates the repo id
        check_hub_access()
    dataset, sidecar = open_dataset(cfg.input_root)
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
        # resolved into a new config, as every setting below: the user's stays as given
        labeller = replace(labeller, tool_rgba=tuple(recorded) if recorded is not None else labeller.resolved_tool_rgba)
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
    frames = [len(episode_rows(dataset, e)) for e in range(dataset.meta.total_episodes)]
    scan = None
    if not cfg.oracle and cfg.poses_from is None:
        next(dataset_camera_frames(dataset, 0, [0]))  # fail fast: depth, calibration, units
        if labeller.self_calibration.enabled and labeller.self_calibration.anchor_root is not None:
            anchor_ds = anchor_dataset(dataset, labeller)  # a wrong anchor fails before any output exists
        from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

        scan = scan_colour(lambda e, rows: seen_through(dataset_camera_frames(dataset, e, rows), sensor, e),
                           frames, float(dataset.fps), labeller, cfg.colour_scan,
                           list(dataset_cameras(dataset.meta.features)), where=str(cfg.input_root))
        if warning := scan.warning():
            print(f"label: {warning}", file=sys.stderr)
    reused = check_poses_from(cfg, labeller, frames) if cfg.poses_from is not None else None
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
    if scan is not None:
        labelling["colour_scan"] = scan.to_record()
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


@releases_writer_lock(lambda cfg: cfg.output_root)
def label_dataset(cfg: LabelConfig, show_progress: bool = True, sensor: SimulatedRig | None = None) -> dict:
    """Label every episode (shards of episodes on the configured executor), then write the dataset.

    Local executor (default): returns the labelled dataset's summary. ``--scale.type=slurm``:
    returns what was submitted; the dataset is written by the last Slurm job. ``sensor`` (Python
    only: benchmarks and tests): a simulated rig (``sim.rig_model.RigModelConfig``) through which
    clean simulated views are seen before labelling; the labelling record keeps it as
    ``simulated_sensor``.
    """
    plan = plan_labelling(cfg, sensor)  # the input checked before the executor (datatrove) is loaded
    from lerobot_precise_labels.scale.executors import execute

    return execute(plan, cfg.scale, workers=cfg.workers, show_progress=show_progress)


