"""`lerobot-precise-labels generate`: scripted demonstrations -> robomimic-format HDF5.

Attempts are numbered; attempt k always uses the same seeds (derived from ``seed`` and k), so
the file's content does not depend on the number of workers or on interruptions: workers run
attempts in parallel, and the main process stores them strictly in attempt order.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.sim.rig import RigConfig, load_rig_file, rig_with_size
from lerobot_precise_labels.sim.robots import robosuite_robot_name
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA


@dataclass
class GenerateConfig:
    """Scripted demonstrations of one task on one arm."""

    task: str = "lift"
    # "iiwa" plays the human demonstrator, "panda" gives robot teleoperation demos (TD)
    robot: str = "iiwa"
    episodes: int = 10  # successful episodes to write
    seed: int = 0
    output: Path = Path("runs/lift_iiwa.hdf5")
    resume: bool = False  # continue an interrupted (or extend a finished) file
    workers: int = 1  # simulator processes
    max_attempts: int | None = None  # default: 2 * episodes + 20
    tool_rgba: list[float] = field(default_factory=lambda: list(DEFAULT_TOOL_RGBA))
    # height = width of the reconstruction cameras (default 256, or the --rig file's sizes)
    reconstruction_size_px: int | None = None
    # a JSON / YAML file of the camera rig (sim/rig.py: RigConfig's fields); default: the built-in rig
    rig: Path | None = None
    # start every episode with the tool at this arm's home tool pose (e.g. "panda": the robot the
    # policy will run on), as a human demonstrator starts at the robot's home; None: the arm's own
    start_at_home_of: str | None = None
    # a finished `generate` file of the same task, robot, seed and scene: write the episodes
    # that follow its own (its next attempts), so that it and --output together hold what one
    # run of their summed --episodes writes. More demonstrations become a new file, and the
    # datasets already made from the first one stay valid
    continue_from: Path | None = None

    def __post_init__(self):
        from lerobot_precise_labels.sim.task_facts import task_facts

        self.output = Path(self.output)
        task_facts(self.task)  # KeyError naming the known tasks, before the simulator is loaded
        if self.continue_from is not None:
            self.continue_from = Path(self.continue_from)
            if self.continue_from.resolve() == self.output.resolve():
                raise ValueError(f"--continue_from={self.continue_from} is --output itself; "
                                 "use --resume=true to extend a file in place")
            if not self.continue_from.is_file():
                from lerobot_precise_labels.io.robomimic_hdf5 import partial_exists

                hint = " (an unfinished run: finish it first with --resume=true)" if partial_exists(
                    self.continue_from) else ""
                raise FileNotFoundError(f"--continue_from={self.continue_from}: no such finished file{hint}")
        require_at_least("--episodes", self.episodes, 1)
        require_at_least("--workers", self.workers, 1)
        if self.max_attempts is not None and self.max_attempts < 1:
            raise ValueError(f"--max_attempts must be >= 1, got {self.max_attempts}")
        if self.start_at_home_of is not None:
            robosuite_robot_name(self.start_at_home_of)  # KeyError naming the choices
        if self.output.suffix not in (".hdf5", ".h5"):
            raise ValueError(f"--output must end in .hdf5 or .h5, got {self.output}")
        self.rig_config()  # a bad rig file or a size that contradicts it fails before any work

    def rig_config(self) -> RigConfig:
        """The rig: the --rig file's (or the built-in one), at --reconstruction_size_px if given."""
        return rig_with_size(load_rig_file(self.rig) if self.rig is not None else RigConfig(),
                             self.reconstruction_size_px, self.rig)

    def scene_args(self) -> dict:
        from lerobot_precise_labels.sim.factory import env_args as make_env_args
        from lerobot_precise_labels.sim.start_pose import home_tool_pose

        rig = self.rig_config()
        start = None
        if self.start_at_home_of is not None and self.start_at_home_of.lower() != self.robot.lower():
            start = home_tool_pose(self.task, self.start_at_home_of).to_dict()
        return make_env_args(self.task, self.robot, tool_rgba=self.tool_rgba, rig=rig, render=True,
                             start_tool_pose=start)


@dataclass
class GenerateSummary:
    output: str
    task: str
    robot: str
    episodes: int
    attempts: int
    failed_attempts: int
    success_rate: float
    frames: int

    def to_json(self) -> str:
        return json.dumps(asdict(self))


# -- worker side ---------------------------------------------------------------------------
_WORKER = {}


def _worker_init(args: dict, task: str, seed: int) -> None:
    from lerobot_precise_labels.scale.processes import die_with_parent
    from lerobot_precise_labels.sim.factory import make_env_from_args

    die_with_parent()
    sim_args = json.loads(json.dumps(args))
    sim_args["env_kwargs"]["has_offscreen_renderer"] = False  # generation needs physics only
    env = make_env_from_args(sim_args)
    _WORKER.update(env=env, task=task, seed=seed)


def _worker_attempt(attempt_index: int):
    from lerobot_precise_labels.sim.episode import run_attempt

    return run_attempt(_WORKER["env"], _WORKER["task"], _WORKER["seed"], attempt_index)


def _in_order(pool: ProcessPoolExecutor, attempts, window: int):
    """Results of ``attempts`` in order, with at most ``window`` submitted and not yet consumed."""
    it = iter(attempts)
    futures: deque = deque()
    for a in itertools.islice(it, window):
        futures.append(pool.submit(_worker_attempt, a))
    while futures:
        result = futures.popleft().result()
        for a in itertools.islice(it, 1):
            futures.append(pool.submit(_worker_attempt, a))
        yield result


def continued_attempt(path: Path, env_args: dict, generation: dict) -> int:
    """The attempt after ``path``'s last: where a file continuing it starts. Refuses a file made
    for another task, robot, seed, start pose or scene, naming what differs."""
    from lerobot_precise_labels.io.robomimic_hdf5 import read_progress

    progress, stored_args = read_progress(path)
    for key in ("task", "robot", "seed", "start_at_home_of"):
        if progress.get(key) != generation.get(key):
            raise ValueError(f"--continue_from={path}: it was generated with {key}={progress.get(key)!r}, "
                             f"this run has {key}={generation.get(key)!r}")
    if stored_args != json.loads(json.dumps(env_args)):
        raise ValueError(f"--continue_from={path}: its scene (env_args) differs from this run's: "
                         "same --rig, --tool_rgba and --reconstruction_size_px are needed")
    return int(progress["next_attempt"])


def generate(cfg: GenerateConfig, show_progress: bool = True) -> GenerateSummary:
    from lerobot_precise_labels.io.robomimic_hdf5 import DemoFileWriter
    from lerobot_precise_labels.sim.tasks import get_task

    spec = get_task(cfg.task)
    args = cfg.scene_args()
    generation = {"task": spec.task_id, "robot": cfg.robot.lower(), "seed": cfg.seed,
                  "start_at_home_of": cfg.start_at_home_of}
    first_attempt = 0
    if cfg.continue_from is not None:
        first_attempt = continued_attempt(cfg.continue_from, args, generation)
        generation["continues"] = {"file": str(cfg.continue_from), "first_attempt": first_attempt}
    writer = DemoFileWriter(cfg.output, args, generation, resume=cfg.resume, first_attempt=first_attempt)
    max_attempts = cfg.max_attempts if cfg.max_attempts is not None else 2 * cfg.episodes + 20
    pending = range(writer.next_attempt, first_attempt + max_attempts)
    bar = tqdm(total=cfg.episodes, initial=min(writer.num_demos, cfg.episodes), desc=f"{spec.task_id}/{cfg.robot}",
               unit="ep", disable=not show_progress)
    pool = None
    try:
        if writer.num_demos < cfg.episodes:
            if cfg.workers > 1:
                # A bounded window of attempts in flight, results taken in attempt order. (With
                # multiprocessing.Pool.imap over every remaining attempt, Pool.terminate() after
                # the last needed episode hung once in its task-handler join under heavy load.)
                pool = ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                           initargs=(args, spec.task_id, cfg.seed))
                results = _in_order(pool, pending, window=2 * cfg.workers)
            else:
                _worker_init(args, spec.task_id, cfg.seed)
                results = map(_worker_attempt, pending)
            for record in results:
                writer.record_attempt(record)
                bar.update(int(record.success))
                bar.set_postfix(failed=writer.progress["failed_attempts"])
                if writer.num_demos >= cfg.episodes:
                    break
    except BaseException:
        writer.close()
        raise
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)  # waits only for the attempts already running
        elif "env" in _WORKER:  # the in-process "worker" of --workers=1
            _WORKER.pop("env").close()
    progress = dict(writer.progress)
    if writer.num_demos < cfg.episodes:
        writer.close()
        raise RuntimeError(
            f"only {writer.num_demos}/{cfg.episodes} successful episodes after {max_attempts} attempts "
            f"for {spec.task_id} on {cfg.robot}; partial file kept at {writer.partial} (raise --max_attempts "
            f"and pass --resume=true)"
        )
    frames = int(writer.f["data"].attrs["total"])
    out = writer.finish()
    attempts = progress["next_attempt"] - first_attempt
    return GenerateSummary(
        output=str(out), task=spec.task_id, robot=cfg.robot, episodes=progress["num_demos"], attempts=attempts,
        failed_attempts=progress["failed_attempts"],
        success_rate=(attempts - progress["failed_attempts"]) / max(attempts, 1), frames=frames,
    )
