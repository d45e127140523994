"""`lerobot-precise-labels mix`: TD and HD episodes -> one training dataset for `lerobot-train`.

Episodes are picked per source with a seeded generator, without replacement (the TD and HD
picks use independent streams, so changing one count never changes the other's episodes).
Each pick keeps only what a policy reads -- the policy cameras, ``observation.state``,
``action``, ``observation.environment_state`` when present -- plus the per-frame provenance
tags ``audit.embodiment``, ``audit.role``, ``audit.state_source`` and
``audit.source_episode``: no depth and no reconstruction views, so training never decodes
them. The parts are joined with LeRobot's ``merge_datasets`` and the statistics recomputed
from the mixed frames. ``meta/precise_labels.json`` records which source episode every mix
episode came from. The output appears at ``output_root`` only when complete.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_precise_labels.compat.lerobot_remove_feature import drop_stale_episode_columns
from lerobot_precise_labels.contract import (
    ACTION_KEY,
    AUDIT_TRUE_STATE,
    ENVIRONMENT_STATE_KEY,
    POLICY_CAMERAS,
    SIDECAR,
    STATE_KEY,
    DatasetLayoutError,
    Sidecar,
    check_environment_state,
    read_sidecar,
    rgb_key,
    write_sidecar,
)
from lerobot_precise_labels.scale.staging import fresh_stage, publish, refuse_existing, releases_writer_lock

PROVENANCE_KEYS = ("audit.embodiment", "audit.role", "audit.state_source", "audit.source_episode")
# sidecar entries of a source that its mix keeps (under mix.sources.<role>)
SOURCE_RECORD_KEYS = ("repo_id", "role", "robot", "labelled", "labelling", "scene_env_args", "source_file",
                      "source_sha256", "converter_version")


PICKS = ("seeded", "first")


class MixError(ValueError):
    """Sources that cannot be mixed as asked; the message names the source and the problem."""


@dataclass
class MixConfig:
    """Pick TD and HD episodes (seeded) and write one training dataset."""

    td_root: Path | None = Path("data/lift_td")
    td_episodes: int = 2
    hd_root: Path | None = Path("data/lift_hd_labelled")
    hd_episodes: int = 2
    seed: int = 0
    output_root: Path = Path("data/mix/lift_2td_2hd")
    repo_id: str | None = None  # default: local/<output_root name>
    # HD episodes must carry estimated labels (run `label` first); false admits an unlabelled
    # HD dataset, whose state/action are the simulator's ground truth (the "HD + true labels"
    # control of benchmarks/policy_lowdim.py)
    require_labelled_hd: bool = True
    # false: no camera streams at all, for low-dimensional policies (observation.state +
    # observation.environment_state): training then decodes no video
    images: bool = True
    # how each source's episodes are picked: "seeded" (a seeded draw without replacement) or
    # "first" (its first N episodes in recorded order: N demonstrations of a larger generated
    # set are then the same ones whatever the set's size)
    pick: str = "seeded"
    # true: HD episodes that `check-robot` found the robot cannot follow are left out before the
    # pick (the HD source must be a check-robot output); the count left out is reported
    hd_robot_feasible: bool = False
    # further HD datasets (other recording sessions of the same task and rig), after --hd_root in
    # the order given: --hd_episodes are picked from all of them together, as if they were one
    # dataset of their episodes end to end ("first": --hd_root's, then the next root's)
    more_hd_roots: list[Path] = field(default_factory=list)

    def __post_init__(self):
        if self.pick not in PICKS:
            raise MixError(f"--pick={self.pick!r}: choose from {', '.join(PICKS)}")
        self.output_root = Path(self.output_root)
        self.td_root = Path(self.td_root) if self.td_root not in (None, "") else None
        self.hd_root = Path(self.hd_root) if self.hd_root not in (None, "") else None
        if self.td_episodes < 0 or self.hd_episodes < 0:
            raise MixError("--td_episodes and --hd_episodes must be >= 0")
        if self.td_episodes + self.hd_episodes == 0:
            raise MixError("nothing to mix: --td_episodes and --hd_episodes are both 0")
        for role, root, n in (("td", self.td_root, self.td_episodes), ("hd", self.hd_root, self.hd_episodes)):
            if n > 0 and root is None:
                raise MixError(f"--{role}_episodes={n} needs --{role}_root")
        self.more_hd_roots = [Path(r) for r in self.more_hd_roots]
        if self.more_hd_roots and self.hd_root is None:
            raise MixError("--more_hd_roots needs --hd_root (the first HD dataset)")
        roots = [r.resolve() for r in [self.hd_root, *self.more_hd_roots] if r is not None]
        if len(set(roots)) != len(roots):
            raise MixError(f"--hd_root and --more_hd_roots name one dataset twice: {[str(r) for r in roots]}")

    def hd_roots(self) -> list[Path]:
        return [self.hd_root, *self.more_hd_roots] if self.hd_root is not None else []


def select_episodes(total: int, count: int, seed: int, stream: int, pick: str = "seeded") -> list[int]:
    """``count`` distinct episode indices out of ``total``, sorted; reproducible per (seed, stream)
    (``pick="first"``: the first ``count``)."""
    if count > total:
        raise MixError(f"asked for {count} episodes, the source has {total}")
    if pick == "first":
        return list(range(count))
    rng = np.random.default_rng([seed, stream])
    return sorted(int(i) for i in rng.choice(total, size=count, replace=False))


def _check_source(root: Path, role: str, require_labelled: bool):
    """A source's files, sidecar, role and environment state, checked without LeRobot (a refusal
    comes in seconds); its sidecar."""
    from lerobot_precise_labels.io.local_dataset import DatasetFilesError, check_local_dataset

    try:
        check_local_dataset(root)  # missing or damaged files named here, never fetched from the Hub
    except DatasetFilesError as e:
        raise MixError(f"{role.upper()} source {e}") from None
    sidecar = read_sidecar(root)
    if sidecar.mix:
        raise MixError(f"{role.upper()} source {root} is itself a mix (meta/precise_labels.json has a 'mix' record, "
                       f"sources {sorted(sidecar.mix.get('sources', {}))}): give the datasets it was mixed from")
    # a labelled dataset holds HD episodes whatever its origin (a lerobot-record recording has no role)
    held = sidecar.role or ("hd" if sidecar.labelled else None)
    if held is None:
        raise MixError(f"{role.upper()} source {root} has no role (meta/precise_labels.json: role missing), so its "
                       f"episodes cannot be counted as {role.upper()}: make it with `lerobot-precise-labels convert "
                       f"--role={role}` (or `label` it, for HD)")
    if held != role:
        raise MixError(f"{role.upper()} source {root} holds {held.upper()} episodes "
                       f"(meta/precise_labels.json role={sidecar.role!r}{', labelled' if sidecar.labelled else ''})")
    if role == "hd" and require_labelled and not sidecar.labelled:
        raise MixError(f"HD source {root} is not labelled: run `lerobot-precise-labels label --input_root={root} "
                       "...` first (or pass --require_labelled_hd=false to train on ground-truth labels)")
    try:
        check_environment_state(json.loads((root / "meta" / "info.json").read_text()).get("features", {}), root)
    except DatasetLayoutError as e:
        raise MixError(f"{role.upper()} source {e}") from e
    return sidecar


def _open_source(root: Path, role: str, require_labelled: bool, images: bool = True):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    sidecar = _check_source(root, role, require_labelled)
    dataset = LeRobotDataset(sidecar.repo_id or f"local/{root.name}", root=root)
    needed = [STATE_KEY, ACTION_KEY, *(rgb_key(c) for c in POLICY_CAMERAS if images)]
    if not images:
        needed.append(ENVIRONMENT_STATE_KEY)
    for key in needed:
        if key not in dataset.meta.features:
            raise MixError(f"{role.upper()} source {root} has no {key!r} feature")
    return dataset, sidecar


def episode_fingerprints(root: Path, episodes: list[int]) -> dict[int, str]:
    """A content hash per episode: of the simulator's true tool states where the dataset keeps
    them (the same demonstration whatever its labels), else of its state and action columns."""
    import hashlib

    import pyarrow.dataset as pads

    data = pads.dataset(str(root / "data"), format="parquet")
    names = set(data.schema.names)
    keys = [AUDIT_TRUE_STATE] if AUDIT_TRUE_STATE in names else [k for k in (STATE_KEY, ACTION_KEY) if k in names]
    table = data.to_table(columns=["episode_index", "frame_index", *keys],
                          filter=pads.field("episode_index").isin(list(episodes)))
    frame = table.to_pandas().sort_values(["episode_index", "frame_index"])
    out = {}
    for e, rows in frame.groupby("episode_index"):
        h = hashlib.sha256()
        for k in keys:
            h.update(np.ascontiguousarray(np.stack(rows[k].to_numpy()), dtype=np.float32).tobytes())
        out[int(e)] = h.hexdigest()
    return out


def _refuse_repeated_episodes(sources: list[tuple[str, Path, list[int]]]) -> None:
    """The same demonstration twice (one dataset given as both sources, a merged copy, the same
    recording labelled twice): refused by content, whatever the paths."""
    seen: dict[str, tuple[str, Path, int]] = {}
    for role, root, picked in sources:
        for e, digest in episode_fingerprints(root, picked).items():
            if digest in seen:
                r0, root0, e0 = seen[digest]
                raise MixError(f"{role.upper()} source {root} episode {e} is the same demonstration as "
                               f"{r0.upper()} source {root0} episode {e0} (equal content): a mix holds each "
                               "demonstration once")
            seen[digest] = (role, root, e)


def _policy_keys(features: dict, images: bool = True) -> list[str]:
    keys = [STATE_KEY, ACTION_KEY, *(rgb_key(c) for c in POLICY_CAMERAS if images)]
    if ENVIRONMENT_STATE_KEY in features:
        keys.append(ENVIRONMENT_STATE_KEY)
    return keys + [k for k in PROVENANCE_KEYS if k in features]


def _check_compatible(parts: list[tuple[str, Path, object]], images: bool) -> None:
    (_, root0, ds0), rest = parts[0], parts[1:]
    keys0 = _policy_keys(ds0.meta.features, images)
    for _role, root, ds in rest:
        if ds.meta.fps != ds0.meta.fps:
            raise MixError(f"{root}: fps {ds.meta.fps} differs from {root0}'s {ds0.meta.fps}")
        if ds.meta.robot_type != ds0.meta.robot_type:
            raise MixError(f"{root}: robot_type {ds.meta.robot_type!r} differs from {root0}'s {ds0.meta.robot_type!r}")
        keys = _policy_keys(ds.meta.features, images)
        if keys != keys0:
            raise MixError(f"{root}: policy features {sorted(set(keys) ^ set(keys0))} are in one source only "
                           f"(vs {root0})")
        for k in keys0:
            a, b = ds0.meta.features[k], ds.meta.features[k]
            if tuple(a["shape"]) != tuple(b["shape"]) or a["dtype"] != b["dtype"] or a.get("names") != b.get("names"):
                raise MixError(f"{root}: feature {k!r} is {b['dtype']} {tuple(b['shape'])}, "
                               f"{root0} has {a['dtype']} {tuple(a['shape'])}")
        sidecars = [read_sidecar(r) for r in (root0, root)]
        if sidecars[0].task and sidecars[1].task and sidecars[0].task != sidecars[1].task:
            raise MixError(f"{root} holds task {sidecars[1].task!r}, {root0} holds {sidecars[0].task!r}")


@releases_writer_lock(lambda cfg: cfg.output_root)
def mix(cfg: MixConfig, show_progress: bool = True) -> dict:
    out = cfg.output_root
    refuse_existing(out)
    # every source checked before LeRobot is imported: a refusal comes in seconds
    for role, roots in (("td", [cfg.td_root] if cfg.td_episodes else []),
                        ("hd", cfg.hd_roots() if cfg.hd_episodes else [])):
        for root in roots:
            _check_source(root, role, cfg.require_labelled_hd)
    from lerobot.datasets.dataset_tools import (
        delete_episodes,
        merge_datasets,
        recompute_stats,
        remove_feature,
    )
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id = cfg.repo_id or f"local/{out.name}"
    sources = []  # (key, root, dataset, sidecar, picked episodes); key: the role, "hd_2"... for further HD roots
    left_out = 0  # HD episodes the robot cannot follow (--hd_robot_feasible)
    if cfg.td_episodes:
        dataset, sidecar = _open_source(cfg.td_root, "td", cfg.require_labelled_hd, cfg.images)
        try:
            picked = select_episodes(dataset.meta.total_episodes, cfg.td_episodes, cfg.seed, 0, cfg.pick)
        except MixError as e:
            raise MixError(f"TD source {cfg.td_root}: {e}") from None
        sources.append(("td", cfg.td_root, dataset, sidecar, picked))
    if cfg.hd_episodes:
        opened, candidates, total = [], [], 0  # candidates: (source, episode) end to end over the HD roots
        for k, root in enumerate(cfg.hd_roots()):
            dataset, sidecar = _open_source(root, "hd", cfg.require_labelled_hd, cfg.images)
            episodes = list(range(dataset.meta.total_episodes))
            if cfg.hd_robot_feasible:
                episodes = _robot_feasible(root, sidecar, episodes)
            total += dataset.meta.total_episodes
            opened.append((root, dataset, sidecar))
            candidates += [(k, e) for e in episodes]
        left_out = total - len(candidates)
        named = cfg.hd_root if len(opened) == 1 else f"{len(opened)} datasets {[str(r) for r in cfg.hd_roots()]}"
        try:
            chosen = [candidates[i] for i in select_episodes(len(candidates), cfg.hd_episodes, cfg.seed, 1, cfg.pick)]
        except MixError as e:
            more = (f" ({left_out} of its {total} episodes left out: the robot cannot follow them, check-robot)"
                    if cfg.hd_robot_feasible else "")
            raise MixError(f"HD source {named}: {e}{more}") from None
        for k, (root, dataset, sidecar) in enumerate(opened):
            picked = [e for j, e in chosen if j == k]
            if picked:
                sources.append(("hd" if k == 0 else f"hd_{k + 1}", root, dataset, sidecar, picked))
    _check_compatible([(r, root, ds) for r, root, ds, _, _ in sources], cfg.images)
    _refuse_repeated_episodes([(key.split("_")[0], root, picked) for key, root, _, _, picked in sources])

    partial = fresh_stage(out)
    parts = []
    for key, _root, dataset, _, picked in sources:
        drop = [k for k in dataset.meta.features if k not in _policy_keys(dataset.meta.features, cfg.images)
                and k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")]
        slim = remove_feature(dataset, drop, output_dir=partial / f"{key}_slim", repo_id=f"mix/{key}_slim")
        slim = drop_stale_episode_columns(slim, drop)  # compat: LeRobot 0.6.1 keeps their stats and video columns
        unpicked = [e for e in range(dataset.meta.total_episodes) if e not in set(picked)]
        part = (delete_episodes(slim, unpicked, output_dir=partial / f"{key}_picked", repo_id=f"mix/{key}_picked")
                if unpicked else slim)
        parts.append(part)
    if len(parts) == 1:
        os.replace(parts[0].root, partial / "dataset")
        merged = LeRobotDataset(repo_id, root=partial / "dataset")
    else:
        merged = merge_datasets(parts, output_repo_id=repo_id, output_dir=partial / "dataset")
    recompute_stats(merged)

    episodes, offset = [], 0
    for key, root, _, sidecar, picked in sources:
        for j, e in enumerate(picked):
            episodes.append({"mix_episode": offset + j, "role": key.split("_")[0], "source_root": str(root.resolve()),
                             "source_repo_id": sidecar.repo_id, "source_episode": e,
                             "labelled": sidecar.labelled, "robot": sidecar.robot})
        offset += len(picked)
    first = sources[0][3]
    sidecar = Sidecar(repo_id=repo_id, task=first.task, instruction=first.instruction,
                      mix={"seed": cfg.seed, "pick": cfg.pick, "images": cfg.images, "td_episodes": cfg.td_episodes, "hd_episodes": cfg.hd_episodes,
                           "hd_robot_feasible": cfg.hd_robot_feasible,
                       # each source's provenance as its own sidecar records it: a mix keeps which
                       # robot, rig and labelling (action rule, labeller, calibration) made its episodes
                       "sources": {key: {"root": str(root.resolve()), "episodes": picked,
                                         **{k: v for k, v in src.to_dict().items() if k in SOURCE_RECORD_KEYS}}
                                   for key, root, _, src, picked in sources},
                       "episodes": episodes})
    write_sidecar(partial / "dataset", sidecar)
    publish(partial / "dataset", out, partial)
    result = {"output_root": str(out), "repo_id": repo_id, "episodes": len(episodes),
              "frames": int(merged.meta.total_frames), "td_episodes": cfg.td_episodes, "hd_episodes": cfg.hd_episodes}
    if cfg.hd_robot_feasible and cfg.hd_episodes:
        result["hd_left_out_infeasible"] = left_out
        print(f"mix: {left_out} HD episodes left out: the robot cannot follow them (check-robot)", file=sys.stderr)
    return result


def _robot_feasible(root: Path, sidecar: Sidecar, episodes: list[int]) -> list[int]:
    """The episodes ``check-robot`` found feasible, from the source's sidecar."""
    record = sidecar.extra.get("robot_check")
    if not record or "verdicts" not in record:
        raise MixError(f"HD source {root}: --hd_robot_feasible=true needs a check-robot output (no robot_check record "
                       f"in {SIDECAR}); run `lerobot-precise-labels check-robot --root={root} --output_root=...` "
                       "and mix that")
    verdicts = record["verdicts"]
    if missing := [e for e in episodes if str(e) not in verdicts]:
        raise MixError(f"HD source {root}: {SIDECAR} robot_check has no verdict for episodes {missing[:5]}")
    return [e for e in episodes if verdicts[str(e)]["feasible"]]
