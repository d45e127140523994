"""`lerobot-precise-labels convert`: a demonstration file -> a LeRobot v3 dataset with RGB-D.

Output is built in ``<output_root>.partial/`` (one finished one-episode shard per episode,
then their aggregate) and moved to ``output_root`` only when complete, so a dataset is never
half-written; ``--resume=true`` keeps the finished shards of an interrupted run. The episodes
run as shards on HF datatrove (``lerobot_precise_labels.scale``: local processes or Slurm).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.contract import ROLE_CODES, Sidecar, calibration_entry, write_sidecar
from lerobot_precise_labels.scale.config import LocalScale, ScaleConfig
from lerobot_precise_labels.scale.plan import EpisodePlan
from lerobot_precise_labels.scale.staging import open_stage, publish, refuse_existing, releases_writer_lock
from lerobot_precise_labels.sim.robots import CONTROL_FREQ_HZ

# the simulator, the renderer and the source readers are imported where a conversion runs, not
# here: `convert --help` and the config's input checks stay instant
if TYPE_CHECKING:
    from lerobot_precise_labels.conversion.render_episode import EpisodeJob

CONVERTER_VERSION = 2  # 2: observation.environment_state


@dataclass
class ConvertConfig:
    """Convert robomimic/MimicGen/`generate` HDF5 into a LeRobot dataset with calibrated RGB-D."""

    input: Path = Path("runs/lift_iiwa.hdf5")
    output_root: Path = Path("data/lift_iiwa")
    repo_id: str = "local/lift_iiwa"
    role: str = "hd"  # "hd" (human demonstrations, labelled later) or "td" (robot teleoperation)
    workers: int = 1
    resume: bool = False
    max_episodes: int | None = None  # convert only the first N demos
    depth_codec: str = "lossless"  # "lossless" (HEVC 12-bit lossless) or "lossy" (HEVC 12-bit, depth_crf)
    depth_crf: int = 12
    depth_min_m: float = 0.1  # quantiser range: depths outside are clipped
    depth_max_m: float = 3.0
    reconstruction_size_px: int | None = None  # rig size for files without our rig (default 256)
    # a JSON / YAML camera rig (sim/rig.py: RigConfig's fields) for files without our rig
    rig: Path | None = None
    # RGB video: H.264 with full-resolution chroma. LeRobot's default (AV1, yuv420p) halves the
    # chroma resolution, which washes the tool's colour out of the few-pixel-wide fingers.
    rgb_codec: str = "h264"
    rgb_pix_fmt: str = "yuv444p"
    rgb_crf: int = 18
    # false: only the policy views (no rig RGB-D): enough for TD datasets that are never
    # labelled, and about three times faster to convert
    reconstruction_views: bool = True
    # false: no policy-view videos (agentview, wrist): for low-dim training sets, which `mix
    # --images=false` would drop anyway; rendering them is about a third of a full conversion
    policy_views: bool = True
    # where the episode shards run: datatrove's local executor with --workers processes
    # (default), or a Slurm job array (see docs/scale.md)
    scale: ScaleConfig = field(default_factory=LocalScale)

    def __post_init__(self):
        self.input, self.output_root = Path(self.input), Path(self.output_root)
        if not self.input.is_file():  # before the simulator and LeRobot are loaded
            raise FileNotFoundError(f"{self.input}: no such file")
        if self.role not in ROLE_CODES:
            raise ValueError(f"--role must be one of {sorted(ROLE_CODES)}, got {self.role!r}")
        if self.depth_codec not in ("lossless", "lossy"):
            raise ValueError(f"--depth_codec must be 'lossless' or 'lossy', got {self.depth_codec!r}")
        require_at_least("--workers", self.workers, 1)
        if not 0 < self.depth_min_m < self.depth_max_m:
            raise ValueError(f"need 0 < depth_min_m < depth_max_m, got {self.depth_min_m}, {self.depth_max_m}")
        from lerobot.configs.video import DepthEncoderConfig, RGBEncoderConfig

        RGBEncoderConfig(**self.rgb_encoder())  # invalid codec options fail here, before any work
        DepthEncoderConfig(**self.depth_encoder())

    def rgb_encoder(self) -> dict:
        return {"vcodec": self.rgb_codec, "pix_fmt": self.rgb_pix_fmt, "crf": self.rgb_crf}

    def depth_encoder(self) -> dict:
        enc = {"depth_min": self.depth_min_m, "depth_max": self.depth_max_m}
        if self.depth_codec == "lossy":
            enc.update(extra_options={}, crf=self.depth_crf)
        return enc


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_calibration(scene_args: dict) -> tuple[dict, int]:
    """Per-camera calibration of our scene and its state dimension 1 + nq + nv."""
    from lerobot_precise_labels.sim.cameras import camera_to_world, intrinsic_matrix
    from lerobot_precise_labels.sim.factory import make_env_from_args
    from lerobot_precise_labels.sim.ground_truth import tool_state

    args = json.loads(json.dumps(scene_args))
    args["env_kwargs"]["has_offscreen_renderer"] = False
    env = make_env_from_args(args)
    env.reset()
    sim, rig = env.sim, env.rig
    cal = {}
    for cam in rig.reconstruction_camera_names:
        cal[cam] = calibration_entry(intrinsic_matrix(sim, cam, rig.reconstruction_height_px, rig.reconstruction_width_px),
                                     rig.reconstruction_height_px, rig.reconstruction_width_px,
                                     camera_to_world=camera_to_world(sim, cam))
    tool_T = tool_state(sim).matrix()
    for cam in rig.policy_cameras:
        K = intrinsic_matrix(sim, cam, rig.policy_height_px, rig.policy_width_px)
        body = sim.model.cam_bodyid[sim.model.camera_name2id(cam)]
        if body == 0:  # fixed in the world
            cal[cam] = calibration_entry(K, rig.policy_height_px, rig.policy_width_px,
                                         camera_to_world=camera_to_world(sim, cam))
        else:  # rides on the gripper: constant in the tool frame
            cal[cam] = calibration_entry(K, rig.policy_height_px, rig.policy_width_px,
                                         camera_to_tool=np.linalg.inv(tool_T) @ camera_to_world(sim, cam))
    state_dim = 1 + sim.model.nq + sim.model.nv
    env.close()
    return cal, state_dim


def _stream_sizes(root: Path, frames: int) -> dict:
    sizes = {}
    videos = root / "videos"
    if videos.exists():
        for key_dir in sorted(p for p in videos.iterdir() if p.is_dir()):
            total = sum(f.stat().st_size for f in key_dir.rglob("*.mp4"))
            sizes[key_dir.name] = round(total / max(frames, 1), 1)
    sizes["data (parquet: state, action, audit)"] = round(
        sum(f.stat().st_size for f in (root / "data").rglob("*.parquet")) / max(frames, 1), 1)
    return sizes


class ConversionPlan(EpisodePlan):
    """Everything decided before any episode is rendered: one job (and one shard) per demo.

    A plan is what an executor's tasks share (`lerobot_precise_labels.scale`): a task converts
    some of its episodes with :meth:`process` (``scale/plan.py``), and :meth:`finish` aggregates
    the shards once all exist. It is picklable, so a Slurm job can carry it.
    """

    stage = "convert"

    def __init__(self, cfg: ConvertConfig, out: Path, partial: Path, run_id: str, jobs: list[EpisodeJob],
                 sidecar: Sidecar, summary: dict):
        self.cfg, self.out, self.partial, self.run_id, self.source = cfg, out, partial, run_id, cfg.input
        self.jobs, self.sidecar, self.summary = jobs, sidecar, summary
        self.episode_lengths = [job.demo.num_samples for job in jobs]
        self.outputs = [Path(job.shard_dir) for job in jobs]

    def run_episode(self, episode: int) -> None:
        from lerobot_precise_labels.conversion.render_episode import convert_episode

        convert_episode(self.jobs[episode])

    def release(self) -> None:
        from lerobot_precise_labels.conversion.render_episode import close_scenes

        close_scenes()

    def finish(self) -> dict:
        """Aggregate the finished shards (episode order), write the sidecar, move into place."""
        from lerobot.datasets.aggregate import aggregate_datasets

        if missing := self.missing():
            raise RuntimeError(f"cannot aggregate {self.partial}: episodes {missing} have no finished shard")
        refuse_existing(self.out)
        dataset_dir = self.partial / "dataset"
        shutil.rmtree(dataset_dir, ignore_errors=True)  # an unfinished aggregate
        aggregate_datasets(
            repo_ids=[f"shard/{Path(j.shard_dir).name}" for j in self.jobs], aggr_repo_id=self.cfg.repo_id,
            roots=[Path(j.shard_dir) for j in self.jobs], aggr_root=dataset_dir,
        )
        write_sidecar(dataset_dir, self.sidecar)
        sizes = _stream_sizes(dataset_dir, self.summary["frames"])
        publish(dataset_dir, self.out, self.partial)
        return {**self.summary, "bytes_per_frame": sizes}


def plan_conversion(cfg: ConvertConfig) -> ConversionPlan:
    """Validate the whole input, prepare ``<output_root>.partial/`` and list the episode jobs."""
    from lerobot_precise_labels.conversion.render_episode import EpisodeJob
    from lerobot_precise_labels.conversion.schema import build_features
    from lerobot_precise_labels.conversion.sources import SourceFile, open_source

    out = Path(cfg.output_root)
    refuse_existing(out)
    # Validate the whole input before anything is written; the scene is built once, to learn
    # its state width and to calibrate its cameras.
    calibration: dict = {}

    def calibrate(scene_args: dict) -> int:
        cal, state_dim = scene_calibration(scene_args)
        calibration.update(cal)
        return state_dim

    source: SourceFile = open_source(cfg.input, scene_state_dim=calibrate,
                                     reconstruction_size_px=cfg.reconstruction_size_px, rig_file=cfg.rig)
    demos = source.demos[: cfg.max_episodes] if cfg.max_episodes else source.demos
    features = build_features(source.rig, calibration, task_id=source.task.task_id,
                              reconstruction=cfg.reconstruction_views, policy=cfg.policy_views)
    fps = int(source.scene_args["env_kwargs"].get("control_freq", CONTROL_FREQ_HZ))
    job_record = {
        "converter_version": CONVERTER_VERSION, "input": str(Path(cfg.input).resolve()),
        "input_sha256": _file_digest(Path(cfg.input)), "config": json.loads(json.dumps(asdict(cfg), default=str)),
    }
    for how_not_what in ("resume", "workers", "scale"):  # may differ between an interrupted run and its resume
        job_record["config"].pop(how_not_what)

    partial, run_id = open_stage(out, job_record, cfg.resume, what="conversion", subdirs=("episodes",))
    shards = partial / "episodes"

    # one process per task encodes its videos in threads; several processes on one machine do not
    parallel_encoding = cfg.workers == 1 or cfg.scale.type == "slurm"
    jobs = [
        EpisodeJob(
            source_path=str(cfg.input), demo=demo, scene_args=source.scene_args, robot=source.robot, role=cfg.role,
            task_id=source.task.task_id, instruction=source.task.instruction, features=features, fps=fps,
            shard_dir=str(shards / f"episode_{i:06d}"), depth_encoder=cfg.depth_encoder(), rgb_encoder=cfg.rgb_encoder(),
            parallel_encoding=parallel_encoding,
        )
        for i, demo in enumerate(demos)
    ]
    frames = int(sum(d.num_samples for d in demos))
    sidecar = Sidecar(
        converter_version=CONVERTER_VERSION, repo_id=cfg.repo_id, role=cfg.role, labelled=False,
        task=source.task.task_id, instruction=source.task.instruction, robot=source.robot,
        source_file=str(Path(cfg.input).resolve()), source_sha256=job_record["input_sha256"],
        source_env_name=source.source_env_name, scene_env_args=source.scene_args,
        action_kinds=sorted({d.action_kind for d in demos}), depth_encoder=cfg.depth_encoder(),
        rgb_encoder=cfg.rgb_encoder(), episodes=len(demos), frames=frames,
    )
    summary = {"output_root": str(out), "repo_id": cfg.repo_id, "episodes": len(demos), "frames": frames,
               "role": cfg.role, "task": source.task.task_id, "robot": source.robot}
    return ConversionPlan(cfg, out, partial, run_id, jobs, sidecar, summary)


@releases_writer_lock(lambda cfg: cfg.output_root)
def convert(cfg: ConvertConfig, show_progress: bool = True) -> dict:
    """Convert every demo (shards of episodes on the configured executor), then aggregate.

    With the local executor (default) this returns the finished dataset's summary; with
    ``--scale.type=slurm`` it returns what was submitted (or, with ``--scale.dry_run=true``,
    the scripts that would be), and the aggregation runs as the last Slurm job.
    """
    from lerobot_precise_labels.scale.executors import execute

    return execute(plan_conversion(cfg), cfg.scale, workers=cfg.workers, show_progress=show_progress)
