"""Where an HD demonstration is lost on the Panda even with perfect labels, scene by scene, as JSON.

    uv run python benchmarks/embodiment_gap.py [--task=three_piece_assembly_d0] [--workdir=runs/executability_n20]
        [--demos=hd|td] [--actions=commanded|<rule>] [--correct_in_hand=false] [--against=earlier.json]

``benchmarks/executability.py``'s ``hd_commanded`` row replays the iiwa's own commanded
setpoints on the Panda: labels that are exactly what the demonstrator commanded, under the same
OSC law. Where that row fails, no label rule is to blame. This benchmark replays the same
setpoints open loop, from the same seeded scenes, and measures per scene what differs between
the two arms:

- per gripper phase (between switches of the commanded gripper), the largest distance between
  the Panda's tool and the iiwa's at the same frame;
- per closed phase, the object held (the free body nearest the iiwa's tool ``SETTLE_FRAMES``
  after the close, if it keeps its place in the iiwa's hand while the tool carries it) and
  how far its pose *in the hand* (its position in the tool frame) on the Panda differs from
  the iiwa's, then and at the phase's end: a demonstrator that plans the object's path from
  how the object sits in its hand (three-piece assembly's does) leaves a tool path that is
  right only for that in-hand pose. The gap is also split into its horizontal and vertical
  parts as the tool points at the phase's end (a peg placed off its socket against one placed
  higher or lower), and the body's rotation in the hand;
- the objects' start distance from the robot base (horizontal), and the Panda's smallest
  joint-limit margin over the replay.

The summary compares failing and successful scenes on each of these with the rank statistic
``auc``: the probability that a failing scene's value exceeds a successful one's (1: every
failure above every success; 0.5: no separation). No threshold is fitted.

Two flags widen the question. ``--actions=<rule>`` replays a label rule's actions, made from
the demonstration's true poses as the labeller makes them, instead of the commanded setpoints.
``--demos=td`` takes the Panda's own demonstrations, so the Panda replays its own scenes: with
a rule, what separates the replay from the demonstration is then the rule alone.

``--correct_in_hand=true`` asks whether seeing the held body is enough: in each carrying phase,
once the grasp has settled, the rest of the phase's setpoints are shifted in the tool frame so
that the body, held as the Panda holds it, follows the path it had in the demonstrator's hand.
The same setpoints otherwise; the correction is read once per grasp from the simulator (what a
policy that observes the objects' poses could infer).

``--against=earlier.json`` compares this run with an earlier one on the same file scene by
scene (``paired``: the scenes only one run succeeds on, and the exact sign test's p), e.g. the
corrected replay against the plain one.

Reads the ``hd_iiwa.hdf5`` (or ``td_panda.hdf5``) of ``--workdir``/``--task``
(``executability.py`` generates both); the file is generated here if it is missing
(``--episodes`` demonstrations of ``--seed``).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse
from intervals import paired_difference, paired_sign_test

# frames after a close before the in-hand pose is read: the fingers close in 6-10 frames on
# these tasks' objects, and the lift that follows has begun by 15
SETTLE_FRAMES = 15
# a body is held when it keeps its place in the hand (within this) while the tool carries it at
# least HELD_MIN_TRAVEL_M: the 3 mm clearance of three-piece assembly's sockets is the scale that
# matters, and a static object drifts by the tool's whole travel
HELD_DRIFT_M = 0.01
HELD_MIN_TRAVEL_M = 0.03

# --demos: the demonstrating robot and its file in <workdir>/<task> (executability.py's names)
DEMO_FILES = {"hd": ("iiwa", "hd_iiwa.hdf5"), "td": ("panda", "td_panda.hdf5")}

_ENVS: dict = {}


def _env(task: str, robot: str):
    key = (task, robot)
    if key not in _ENVS:
        from lerobot_precise_labels.sim.factory import make_env

        _ENVS[key] = make_env(task, robot, render=False, seed=0)
    return _ENVS[key]


def _free_bodies(sim) -> list[int]:
    m = sim.model
    return [int(m.jnt_bodyid[j]) for j in range(m.njnt) if m.jnt_type[j] == 0]  # mjJNT_FREE: the task's objects


def _poses(sim, bodies: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tool position (3,) and rotation (3, 3), and the bodies' positions (B, 3) and rotations (B, 3, 3)."""
    from lerobot_precise_labels.sim.ground_truth import tool_state

    ts = tool_state(sim)
    return (ts.pos_m, ts.rot, np.array(sim.data.body_xpos[bodies]),
            np.array(sim.data.body_xmat[bodies]).reshape(-1, 3, 3))


def _in_hand(frame: tuple, body: int) -> np.ndarray:
    pos, rot, objects, _ = frame
    return rot.T @ (objects[body] - pos)


def _held_body(demo: list, first: int, last: int) -> int | None:
    """The body the iiwa carries from frame ``first`` to ``last``: the nearest to its tool whose
    position in the tool frame drifts less than ``HELD_DRIFT_M`` while the tool travels more
    than ``HELD_MIN_TRAVEL_M``; None for a closed gripper that holds nothing (coffee's lid push)."""
    travel = max(np.linalg.norm(demo[t][0] - demo[first][0]) for t in range(first, last + 1))
    if travel < HELD_MIN_TRAVEL_M:
        return None
    body = int(np.argmin(np.linalg.norm(demo[first][2] - demo[first][0], axis=1)))
    drift = max(np.linalg.norm(_in_hand(demo[t], body) - _in_hand(demo[first], body)) for t in range(first, last + 1))
    return body if drift < HELD_DRIFT_M else None


def _in_hand_gap_mm(demo_frame: tuple, replay_frame: tuple, body: int) -> float:
    """How far ``body`` sits from where it sat in the iiwa's hand, in the tool frame (mm)."""
    return round(float(np.linalg.norm(_in_hand(replay_frame, body) - _in_hand(demo_frame, body)) * 1000), 2)


def _in_hand_gap_parts(demo_frame: tuple, replay_frame: tuple, body: int, insertion_rot: np.ndarray) -> dict:
    """The in-hand gap split by what it does at the insertion: its horizontal and vertical parts
    (mm) once the tool has the attitude ``insertion_rot`` (a horizontal offset moves a peg off its
    socket; a vertical one only changes how deep it goes), and the body's rotation in the hand
    off the iiwa's (deg)."""
    world = insertion_rot @ (_in_hand(replay_frame, body) - _in_hand(demo_frame, body))
    in_hand_rot = [f[1].T @ f[3][body] for f in (demo_frame, replay_frame)]
    cos = (np.trace(in_hand_rot[0].T @ in_hand_rot[1]) - 1) / 2
    return {"in_hand_gap_horizontal_mm": round(float(np.linalg.norm(world[:2]) * 1000), 2),
            "in_hand_gap_vertical_mm": round(float(abs(world[2]) * 1000), 2),
            "in_hand_rotation_gap_deg": round(float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))), 2)}


def _gripper_phases(commanded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: whether the gripper is commanded closed, and the index of its phase (between
    switches of the command)."""
    closed = commanded[:, 9] > 0  # the command: +1 closes
    return closed, np.concatenate([[0], np.cumsum(closed[1:] != closed[:-1])])


def _held_phases(commanded: np.ndarray, demo: list) -> list[tuple[int, int, int]]:
    """(settle frame, last frame, held body) of each closed-gripper phase in which the demonstrator
    carries a body."""
    closed, phase = _gripper_phases(commanded)
    out = []
    for k in range(int(phase.max()) + 1):
        frames = np.flatnonzero(phase == k)
        frames = frames[frames >= 1]
        if len(frames) and closed[frames[0]]:
            first = int(frames[min(SETTLE_FRAMES, len(frames) - 1)])
            held = _held_body(demo, first, int(frames[-1]))
            if held is not None:
                out.append((first, int(frames[-1]), held))
    return out


def _in_hand_correction(demo_frame: tuple, replay_frame: tuple, body: int) -> tuple[np.ndarray, np.ndarray]:
    """The tool-frame transform D (position, rotation) that puts the body, held as the Panda holds
    it, where the demonstrator's hand put it: tool' = tool * D with D = H_demo * H_panda^-1, H
    the body's pose in the tool frame."""
    def hand(frame):
        return _in_hand(frame, body), frame[1].T @ frame[3][body]

    (p_d, r_d), (p_p, r_p) = hand(demo_frame), hand(replay_frame)
    rot = r_d @ r_p.T
    return p_d - rot @ p_p, rot


def _corrected(action: np.ndarray, correction: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix

    d_pos, d_rot = correction
    rot = matrix_from_rot6d(action[3:9])
    return np.concatenate([action[:3] + rot @ d_pos, rot6d_from_matrix(rot @ d_rot), action[9:]])


def scene_report(job: tuple) -> dict:
    """One HD demonstration: the iiwa's frames restored from its recorded states, the Panda's from
    an open-loop replay of the iiwa's commanded setpoints in the same scene."""
    import h5py
    from executability import actions_for, demo_arrays, rule_configs

    from lerobot_precise_labels.sim.episode import reset_to_scene_seed
    from lerobot_precise_labels.sim.vectors import robosuite_action

    task, path, name, demo_robot, actions, correct_in_hand = job
    with h5py.File(path, "r") as f:
        g = f["data"][name]
        states, seed = g["states"][:], int(g.attrs["scene_seed"])
        realised, commanded = demo_arrays(g)
    if actions != "commanded":  # the rule, as the labeller applies it, on the demonstration's true poses
        commanded = actions_for(realised, rule_configs(path.parent / "action_model.json")[actions])
    T = len(commanded)
    source, panda = _env(task, demo_robot), _env(task, "panda")
    bodies = _free_bodies(panda.sim)
    names = [panda.sim.model.body_id2name(b) for b in bodies]

    reset_to_scene_seed(source, seed)
    demo = []
    for t in range(T):
        source.sim.set_state_from_flattened(states[t])
        source.sim.forward()
        demo.append(_poses(source.sim, bodies))

    reset_to_scene_seed(panda, seed)
    panda.sim.forward()
    model = panda.sim.model
    base = np.array(panda.sim.data.body_xpos[model.body_name2id(panda.robots[0].robot_model.root_body)])
    start_objects = np.array(panda.sim.data.body_xpos[bodies])
    joints = panda.robots[0].robot_model.joints
    qadr = [model.jnt_qposadr[model.joint_name2id(j)] for j in joints]
    limits = np.array([model.jnt_range[model.joint_name2id(j)] for j in joints])
    replay, margin_rad, success, steps = [None], np.inf, False, T
    corrections = {first: (last, held) for first, last, held in _held_phases(commanded, demo)} if correct_in_hand else {}
    correction, corrected_until = None, -1
    for t in range(T - 1):
        if t in corrections:  # the replay's frame t is the state after action t-1: read the grasp, correct from t on
            corrected_until, held = corrections[t]
            correction = _in_hand_correction(demo[t], replay[t], held)
        action = _corrected(commanded[t], correction) if t <= corrected_until else commanded[t]
        panda.step(robosuite_action(action))
        panda.sim.forward()
        replay.append(_poses(panda.sim, bodies))
        q = panda.sim.data.qpos[qadr]
        m = np.minimum(q - limits[:, 0], limits[:, 1] - q)
        if m.min() < margin_rad:
            margin_rad, margin_joint = float(m.min()), joints[int(m.argmin())]
        if panda._check_success():
            success, steps = True, t + 1
            break

    closed, phase = _gripper_phases(commanded)
    phases = []
    for k in range(int(phase[: steps + 1].max()) + 1):
        frames = np.flatnonzero(phase[: steps + 1] == k)
        frames = frames[frames >= 1]  # the replay's first frame is the state after action 0
        if not len(frames):
            continue
        dep = [np.linalg.norm(replay[t][0] - demo[t][0]) * 1000 for t in frames]
        row = {"phase": k, "gripper": "closed" if closed[frames[0]] else "open", "frames": int(len(frames)),
               "max_tool_departure_mm": round(float(max(dep)), 1)}
        if closed[frames[0]]:
            first = int(frames[min(SETTLE_FRAMES, len(frames) - 1)])
            held = _held_body(demo, first, int(frames[-1]))
            row["held"] = None if held is None else names[held]
            if held is not None:
                row |= {"in_hand_gap_mm": _in_hand_gap_mm(demo[first], replay[first], held),  # after the settle
                        "in_hand_gap_mm_at_end": _in_hand_gap_mm(demo[frames[-1]], replay[frames[-1]], held)}
                # the gap read after the settle, pointed as the Panda's tool points at the phase's
                # end (where the piece is placed)
                row |= _in_hand_gap_parts(demo[first], replay[first], held, replay[frames[-1]][1])
        phases.append(row)
    reach = np.linalg.norm(start_objects[:, :2] - base[:2], axis=1)
    return {"demo": name, "scene_seed": seed, "success": success, "phases": phases,
            "max_tool_departure_mm": max(p["max_tool_departure_mm"] for p in phases),
            **{f"max_{key}": max((p[key] for p in phases if p.get("held")), default=None)
               for key in ("in_hand_gap_mm", "in_hand_gap_horizontal_mm", "in_hand_gap_vertical_mm",
                           "in_hand_rotation_gap_deg")},
            "nearest_object_to_base_m": round(float(reach.min()), 3),
            "min_joint_margin_deg": round(float(np.degrees(margin_rad)), 1), "min_margin_joint": margin_joint}


def auc(failed: list[float], succeeded: list[float]) -> float | None:
    """P(a failing scene's value > a successful one's), ties counting half (Mann-Whitney)."""
    if not failed or not succeeded:
        return None
    f, s = np.asarray(failed, float)[:, None], np.asarray(succeeded, float)[None, :]
    return round(float(((f > s) + 0.5 * (f == s)).mean()), 3)


def summarise(scenes: list[dict]) -> dict:
    fail = [s for s in scenes if not s["success"]]
    ok = [s for s in scenes if s["success"]]
    out: dict = {"scenes": len(scenes), "successes": len(ok)}
    # each diagnostic oriented so that larger is worse: nearness to the base and joint margin flip sign
    for key, sign in (("max_in_hand_gap_mm", 1), ("max_in_hand_gap_horizontal_mm", 1), ("max_in_hand_gap_vertical_mm", 1),
                      ("max_in_hand_rotation_gap_deg", 1), ("max_tool_departure_mm", 1),
                      ("nearest_object_to_base_m", -1), ("min_joint_margin_deg", -1)):
        v_fail = [s[key] for s in fail if s.get(key) is not None]
        v_ok = [s[key] for s in ok if s.get(key) is not None]
        out[key] = {"failed": {"median": float(np.median(v_fail)) if v_fail else None,
                               "range": [min(v_fail), max(v_fail)] if v_fail else None},
                    "succeeded": {"median": float(np.median(v_ok)) if v_ok else None,
                                  "range": [min(v_ok), max(v_ok)] if v_ok else None},
                    "auc_failed_worse": auc([sign * v for v in v_fail], [sign * v for v in v_ok])}
    return out


def read_against(path: Path, source: Path, demos: list[str]) -> dict[str, bool]:
    """The earlier run ``--against`` names: its success per demonstration, after checking that it
    replayed the same file's demonstrations (a comparison of other scenes would not be paired)."""
    try:
        earlier = json.loads(path.read_text())
        theirs = {s["demo"]: bool(s["success"]) for s in earlier["scenes"]}
    except (OSError, ValueError, KeyError, TypeError) as e:
        sys.exit(f"embodiment_gap.py: error: --against={path}: not an embodiment_gap.py JSON ({e})")
    if earlier.get("source") != str(source):
        sys.exit(f"embodiment_gap.py: error: --against={path} replayed {earlier.get('source')}, not {source}")
    if sorted(theirs) != sorted(demos):
        sys.exit(f"embodiment_gap.py: error: --against={path} holds demonstrations {sorted(theirs)[:3]}..., "
                 f"not the {len(demos)} of {source}")
    return theirs


def paired_against(scenes: list[dict], theirs: dict[str, bool], path: Path) -> dict:
    """This run against the earlier one scene by scene: the scenes only one of them succeeds on
    and the exact sign test's two-sided p."""
    mine, earlier = [s["success"] for s in scenes], [theirs[s["demo"]] for s in scenes]
    test = paired_sign_test(mine, earlier)
    return {"against": str(path), "scenes": test["scenes"], "only_this_run": test["x_only"],
            "only_against": test["y_only"], "p_two_sided": test["p_two_sided"],
            # this run's success minus the earlier one's, 95% (intervals.paired_difference)
            "difference_ci95": paired_difference(mine, earlier)["ci95"],
            "gained": [s["demo"] for s in scenes if s["success"] and not theirs[s["demo"]]],
            "lost": [s["demo"] for s in scenes if theirs[s["demo"]] and not s["success"]]}


@dataclass
class EmbodimentGapConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    task: str = "three_piece_assembly_d0"
    workdir: Path = Path("runs/executability_n20")  # reads <workdir>/<task>/hd_iiwa.hdf5 (or td_panda.hdf5)
    # hd: the iiwa's demonstrations; td: the Panda's own, which isolates what a rule loses from
    # what the embodiment loses
    demos: str = "hd"
    # commanded: the demonstrator's own setpoints (perfect labels); or a rule of executability.py
    # (next_pose_1, next_pose_4, controller_inverse, fitted, ilc) applied to the demonstration's true poses
    actions: str = "commanded"
    # true: in each carrying phase, once the grasp has settled, shift the rest of the phase's tool
    # setpoints so that the held body follows the path it had in the demonstrator's hand (an
    # executor that sees how the body sits in the Panda's hand; the policy's environment state
    # holds the same information)
    correct_in_hand: bool = False
    # an earlier run's JSON on the same file (e.g. without --correct_in_hand): compare the two
    # scene by scene (exact sign test) in the output's "paired"
    against: Path | None = None
    episodes: int = 20  # demonstrations to generate if the file is missing
    seed: int = 0  # of the generated scenes (executability.py's --seed)
    workers: int = 2  # replay processes


def main() -> None:
    import h5py
    from executability import RULES
    from tqdm import tqdm

    a = parse(EmbodimentGapConfig)
    if a.demos not in DEMO_FILES:
        sys.exit(f"embodiment_gap.py: error: --demos must be one of {sorted(DEMO_FILES)}, got {a.demos!r}")
    if a.actions not in ("commanded", *RULES):
        sys.exit(f"embodiment_gap.py: error: --actions must be 'commanded' or a rule of {list(RULES)}, got {a.actions!r}")
    robot, filename = DEMO_FILES[a.demos]
    path = a.workdir / a.task / filename
    if a.against is not None and not a.against.is_file():
        sys.exit(f"embodiment_gap.py: error: --against={a.against}: no such file")
    if a.actions == "fitted" and not (path.parent / "action_model.json").exists():
        sys.exit(f"embodiment_gap.py: error: --actions=fitted needs {path.parent / 'action_model.json'} "
                 "(benchmarks/executability.py fits it)")
    if not path.exists():
        from lerobot_precise_labels.sim.generate import GenerateConfig, generate

        path.parent.mkdir(parents=True, exist_ok=True)
        generate(GenerateConfig(task=a.task, robot=robot, episodes=a.episodes, seed=a.seed, output=path,
                                workers=a.workers), show_progress=True)
    from lerobot_precise_labels.io.robomimic_hdf5 import demo_order

    with h5py.File(path, "r") as f:
        jobs = [(a.task, path, name, robot, a.actions, a.correct_in_hand) for name in demo_order(f["data"])]
    theirs = read_against(a.against, path, [job[2] for job in jobs]) if a.against else None
    with mp.get_context("spawn").Pool(a.workers) as pool:
        scenes = list(tqdm(pool.imap(scene_report, jobs), total=len(jobs), unit="episode", desc="replay",
                           file=sys.stderr))
    print(json.dumps({"benchmark": "embodiment_gap", "task": a.task, "source": str(path), "actions": a.actions,
                      "correct_in_hand": a.correct_in_hand,
                      "settle_frames": SETTLE_FRAMES, "summary": summarise(scenes),
                      "paired": paired_against(scenes, theirs, a.against) if theirs is not None else None,
                      "scenes": scenes}, indent=1))


if __name__ == "__main__":
    main()
