"""Before tracking: is the tool's colour where the tool is, and only there?

A few frames spread over a few episodes are segmented and fused as tracking does them
(``observe.fuse_tool_views``), without any registration. What they show decides, in seconds,
what a full tracking run would otherwise find out only at its end:

- the colour in no sampled frame: a wrong ``--labeller.tool_rgba`` (refused: nothing to track);
- a second large cluster of the colour beside the tool: another object painted like it, whose
  frames the identity check must then catch one by one (said, with cameras and frames);
- a cluster that never moves over a sampled span of several seconds: a static object of the
  tool's colour, or no demonstration (said).

The episode's own verdict after tracking (``episode.colour_report``) covers every frame; this
scan is the early warning and is recorded in the labelled dataset's sidecar (``colour_scan``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lerobot_precise_labels.labelling.episode import (
    ELSEWHERE_MIN_SHARE,
    ELSEWHERE_MIN_VOXELS,
    STATIC_CLUSTER_M,
    LabellerConfig,
    LabellingError,
)
from lerobot_precise_labels.labelling.observe import fuse_tool_views

# a cluster still over this much of an episode is called static (a demonstration's first and
# last seconds may be still; 5 s of sampled frames that all stay within STATIC_CLUSTER_M are not)
STATIC_MIN_SPAN_S = 5.0


@dataclass
class ColourScanConfig:
    """The check before tracking (``--colour_scan.*``): sampled frames segmented, not tracked."""

    episodes: int = 3  # episodes sampled, spread evenly over the dataset; 0 turns the scan off
    frames_per_episode: int = 8  # frames sampled per episode, spread evenly over it

    def __post_init__(self):
        if self.episodes < 0 or self.frames_per_episode < 2:
            raise ValueError(f"--colour_scan: episodes must be >= 0 and frames_per_episode >= 2, got "
                             f"{self.episodes}, {self.frames_per_episode}")

    def sampled_episodes(self, total: int) -> list[int]:
        if self.episodes == 0 or total == 0:
            return []
        return sorted({int(e) for e in np.linspace(0, total - 1, min(self.episodes, total)).round()})

    def sampled_frames(self, length: int) -> list[int]:
        return sorted({int(f) for f in np.linspace(0, length - 1, min(self.frames_per_episode, length)).round()})


@dataclass
class EpisodeScan:
    """What one episode's sampled frames show of the tool's colour."""

    episode: int
    frames: list[int]  # the sampled frames (indices within the episode)
    tool_points: list[int]  # per sampled frame: points of the colour near the anchoring cluster
    tool_voxels: list[int]  # the same in voxels of 4 mm
    elsewhere_voxels: list[int]  # per sampled frame: voxels of the colour farther away
    second_object_frames: list[int] = field(default_factory=list)
    cameras: list[str] = field(default_factory=list)  # the cameras that see most of the second object
    static: bool = False

    @property
    def suspicious(self) -> bool:
        return bool(self.second_object_frames) or self.static

    def text(self) -> str:
        said = []
        if self.second_object_frames:
            said.append(f"a second object of the tool's colour ({max(self.elsewhere_voxels)} voxels of 4 mm) in "
                        f"frames {', '.join(map(str, self.second_object_frames))}, seen by {', '.join(self.cameras)}")
        if self.static:
            said.append(f"the colour's cluster stays within {STATIC_CLUSTER_M * 100:.0f} cm over frames "
                        f"{self.frames[0]}-{self.frames[-1]}: a static object of the tool's colour, or no demonstration")
        return f"episode {self.episode}: " + "; ".join(said)

    def to_record(self) -> dict:
        return {"episode": self.episode, "frames": self.frames, "tool_points": self.tool_points,
                "tool_voxels": self.tool_voxels,
                "elsewhere_voxels": self.elsewhere_voxels, "second_object_frames": self.second_object_frames,
                "cameras": self.cameras, "static": self.static}


@dataclass
class ColourScan:
    """The scan of a dataset: its sampled episodes, and what to tell the user."""

    tool_rgba: tuple[float, ...]
    episodes: list[EpisodeScan]

    @property
    def suspicious(self) -> list[EpisodeScan]:
        return [e for e in self.episodes if e.suspicious]

    def warning(self) -> str | None:
        if not self.suspicious:
            return None
        return ("before tracking, the tool's colour rgba=" + str(self.tool_rgba) + " is not the tool's alone: "
                + "; ".join(e.text() for e in self.suspicious)
                + ". Frames whose fit is not the gripper are flagged as they are tracked (the identity check); "
                "look at those frames in the cameras named, and repaint the other object or set --labeller.tool_rgba "
                "and --labeller.hue_tolerance_deg to the tool's paint alone (simulated scenes: "
                "`lerobot-precise-labels check-colour`)")

    def to_record(self) -> dict:
        return {"tool_rgba": list(self.tool_rgba), "episodes": [e.to_record() for e in self.episodes],
                "suspicious_episodes": [e.episode for e in self.suspicious]}


def scan_episode(views_of: Callable[[int, list[int]], list[list]], episode: int, length: int, fps: float,
                 labeller: LabellerConfig, cfg: ColourScanConfig, camera_names: list[str]) -> EpisodeScan:
    """One episode's sampled frames (``views_of(episode, frames)``: their views, in order)."""
    colour = labeller.colour_range()
    frames = cfg.sampled_frames(length)
    fused = [fuse_tool_views(views, colour, erode_px=labeller.erode_px, points=labeller.points)
             for views in views_of(episode, frames)]
    points = [len(f.points) for f in fused]
    tool = [f.tool_voxels for f in fused]
    elsewhere = [f.elsewhere_voxels for f in fused]
    second = [i for i, f in enumerate(fused)
              if f.elsewhere_voxels >= max(ELSEWHERE_MIN_VOXELS, ELSEWHERE_MIN_SHARE * f.tool_voxels)]
    cameras: list[str] = []
    if second:
        seen = np.sum([fused[i].elsewhere_by_camera for i in second], axis=0)
        if seen.max() > 0:
            cameras = [camera_names[c] if c < len(camera_names) else f"camera {c}"
                       for c in np.flatnonzero(seen >= 0.25 * seen.max())]
    centres = np.array([f.centre_m for f in fused if np.all(np.isfinite(f.centre_m))]).reshape(-1, 3)
    span_s = (frames[-1] - frames[0]) / fps if fps > 0 else 0.0
    static = bool(len(centres) >= 3 and span_s >= STATIC_MIN_SPAN_S and
                  np.max(np.linalg.norm(centres - np.median(centres, axis=0), axis=1)) < STATIC_CLUSTER_M)
    return EpisodeScan(episode, frames, points, tool, elsewhere, [frames[i] for i in second], cameras, static)


def scan_colour(views_of: Callable[[int, list[int]], list[list]], lengths: list[int], fps: float,
                labeller: LabellerConfig, cfg: ColourScanConfig, camera_names: list[str],
                where: str = "dataset") -> ColourScan:
    """Scan the sampled episodes of a dataset whose episodes have ``lengths`` frames; refuse a colour
    that no sampled frame shows enough of to track (``where`` names the dataset in that refusal)."""
    scans = [scan_episode(views_of, e, lengths[e], fps, labeller, cfg, camera_names)
             for e in cfg.sampled_episodes(len(lengths)) if lengths[e] > 0]
    rgba = tuple(float(c) for c in labeller.resolved_tool_rgba)
    need = labeller.tracker.min_tool_points  # fewer in every frame: the tracker would never start
    if scans and all(max(s.tool_points) < need for s in scans):
        most = max(max(s.tool_points) for s in scans)
        raise LabellingError(
            f"{where}: the tool's colour rgba={rgba} is in none of the {sum(len(s.frames) for s in scans)} frames "
            f"sampled from episodes {[s.episode for s in scans]} (at most {most} points of it in a frame; tracking "
            f"needs {need}). Check --labeller.tool_rgba and --labeller.hue_tolerance_deg against the painted "
            "tool; --colour_scan.episodes=0 skips this check")
    return ColourScan(rgba, scans)
