"""check-robot: the Panda's inverse kinematics of labelled tool poses, its margins and verdicts.

Real robosuite scenes and real datasets: TD episodes of the Panda itself are all feasible (no
false alarm), and infeasibility planted on purpose (the scene shifted out of reach, a wrist
turned past its joint limit, a segment replayed at 3x speed) is caught at the frame it starts."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix
from lerobot_precise_labels.sim.robot_check import (
    ROBOT_COLUMNS,
    CheckRobotConfig,
    RobotCheckConfig,
    RobotCheckError,
    RobotModel,
    check_robot,
    check_trajectory,
    plot_margins,
    verdict,
)

START = 40  # where each planted infeasibility begins


@pytest.fixture(scope="module")
def panda_lift(tmp_path_factory):
    """One whole Panda lift demonstration's true tool states, and the robot's model in lift."""
    import h5py

    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    path = tmp_path_factory.mktemp("robot_check") / "lift_panda.hdf5"
    generate(GenerateConfig(task="lift", robot="panda", episodes=1, seed=7, output=path), show_progress=False)
    with h5py.File(path) as f:
        g = f["data/demo_0"]
        rot = Rotation.from_quat(g["obs/tool_quat_xyzw"][:]).as_matrix()
        state = np.concatenate([g["obs/tool_pos_m"][:], rot6d_from_matrix(rot), g["obs/tool_opening_m"][:]], axis=1)
    return state, RobotModel("lift", "panda")


def _first(state, model):
    cfg = RobotCheckConfig()
    margins = check_trajectory(model, state, 20.0, cfg)
    return verdict(margins, cfg), margins


def test_the_pandas_own_demonstration_is_feasible_with_margins(panda_lift):
    state, model = panda_lift
    v, m = _first(state, model)
    assert v.feasible, v
    assert v.worst["residual_mm"] < 0.5 and v.worst["limit_margin_deg"] > 5 and v.worst["speed_ratio"] < 0.8, v.worst
    assert v.worst["accel_ratio"] < 0.8 and v.worst["sigma_min"] > 0.05 and v.worst["collision_frames"] == 0, v.worst
    assert m.joints_rad.shape == (len(state), 7)


def _panda_as_a_users_mjcf(path):
    """The lift scene with the Panda, saved as the MJCF file a user would bring, with the names a
    user gives on the command line: the tool site, the arm's 7 joints, the gripper's body."""
    import mujoco

    from lerobot_precise_labels.sim.factory import make_env
    from lerobot_precise_labels.sim.ground_truth import GRIP_SITE
    from lerobot_precise_labels.sim.robots import (
        JOINT_ACCELERATION_LIMITS_RAD_S2,
        JOINT_VELOCITY_LIMITS_RAD_S,
    )

    env = make_env("lift", "panda", render=False)
    try:
        model = env.sim.model._model
        mujoco.mj_saveLastXML(str(path), model)  # the XML robosuite's scene was compiled from
        r = env.robots[0]
        body = int(model.site_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, GRIP_SITE)])
        while mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.body_parentid[body])).startswith("gripper0"):
            body = int(model.body_parentid[body])
        return dict(robot=str(path), tool_site=GRIP_SITE, joints=list(r.robot_joints), home_rad=list(r.init_qpos),
                    velocity_limits_rad_s=list(JOINT_VELOCITY_LIMITS_RAD_S["panda"]),
                    acceleration_limits_rad_s2=list(JOINT_ACCELERATION_LIMITS_RAD_S2["panda"]),
                    gripper_body=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body))
    finally:
        env.close()


def test_a_users_mjcf_file_gives_the_margins_of_the_same_robot_by_name(panda_lift, tmp_path):
    """A robot of one's own as an MJCF file: the Panda's scene saved as a file gives, frame for
    frame, the margins of robosuite's Panda by name (same kinematics, limits and posture), and its
    arm links are checked against the file's fixed bodies; a file without what the check needs is
    refused by name before any work."""
    from lerobot_precise_labels.sim.robot_check import check_states, robot_model

    state, named = panda_lift
    mine = _panda_as_a_users_mjcf(tmp_path / "my_arm.xml")
    cfg = RobotCheckConfig(**mine)
    model = robot_model(None, cfg)
    assert len(model.arm_geoms) > 5 and len(model.fixed_geoms) > 0  # the links, and the table
    a, b = check_trajectory(named, state, 20.0, RobotCheckConfig()), check_trajectory(model, state, 20.0, cfg)
    for key in ("residual_mm", "residual_deg", "limit_margin_deg", "speed_ratio", "accel_ratio", "sigma_min"):
        np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=1e-6, atol=1e-6, err_msg=key)
    assert not b.collision.any() and np.abs(b.joints_rad - a.joints_rad).max() < 1e-6
    # out of reach in the file's world as in the scene's, caught at the same frame
    far = state.copy()
    far[START:, 0] += 0.6
    assert verdict(check_trajectory(model, far, 20.0, cfg), cfg).first_infeasible_frame == START
    _, record = check_states(state, np.zeros(len(state), int), 20.0, None, cfg)
    assert record["robot"] == str(tmp_path / "my_arm.xml") and record["feasible_episodes"] == 1, record
    # the arm pushed into the table is a collision: the file's fixed bodies are the scene
    low = state.copy()
    low[START:, 2] = 0.70  # 10 cm under the table top (0.8 m): the hand is in the table
    assert check_trajectory(model, low, 20.0, cfg).collision[START:].any()
    for change, says in (({"tool_site": None}, "needs --check.tool_site"),
                         ({"velocity_limits_rad_s": None}, "needs --check.velocity_limits_rad_s"),
                         ({"robot": str(tmp_path / "none.xml")}, "no such MJCF file")):
        with pytest.raises(ValueError, match=says):
            RobotCheckConfig(**{**mine, **change})
    for change, says in (({"velocity_limits_rad_s": [2.0] * 6}, r"6 values for 7 arm joints"),
                         ({"tool_site": "tip"}, r"no site named 'tip'"),
                         ({"joints": None}, r"joints .* have no range|values for")):
        with pytest.raises(RobotCheckError, match=says):
            robot_model(None, RobotCheckConfig(**{**mine, **change}))
    with pytest.raises(ValueError, match="--check.tool_site describes a robot's own MJCF file"):
        RobotCheckConfig(robot="panda", tool_site="x")
    with pytest.raises(RobotCheckError, match="give --task"):
        robot_model(None, RobotCheckConfig())


def test_a_scene_shifted_out_of_reach_is_caught_where_it_starts(panda_lift):
    state, model = panda_lift
    far = state.copy()
    far[START:, 0] += 0.6  # 60 cm further from the base
    v, m = _first(far, model)
    assert not v.feasible and v.first_infeasible_frame == START and "out of reach" in v.why[0], v
    assert m.residual_mm[START] > 100


def test_a_wrist_turned_past_its_joint_limit_is_caught_where_the_joint_reaches_it(panda_lift):
    """A whole turn about the approach axis, smooth over 6 s (within the joints' speed and
    acceleration limits): infeasible from the frame where a joint reaches its limit, not before."""
    state, model = panda_lift
    turn = 120
    turned = np.concatenate([state, np.repeat(state[-1:], turn, axis=0)])  # time for the turn
    rot = matrix_from_rot6d(turned[:, 3:9])
    for t in range(START, len(turned)):
        angle = np.pi * (1 - np.cos(np.pi * min(1.0, (t - START) / turn)))
        turned[t, 3:9] = rot6d_from_matrix(rot[t] @ Rotation.from_rotvec([0, 0, angle]).as_matrix())
    v, m = _first(turned, model)
    assert not v.feasible and START < v.first_infeasible_frame < START + turn, v
    assert any("joint at its limit" in w for w in v.why), v
    f = v.first_infeasible_frame
    assert m.limit_margin_deg[f] < 0.5 and m.limit_margin_deg[f - 10] > m.limit_margin_deg[f], m.limit_margin_deg[f - 10:f + 1]
    assert m.speed_ratio[:f].max() < 1 and m.accel_ratio[:f].max() < 1  # the limit stopped it, not speed


def test_a_segment_replayed_faster_needs_proportionally_faster_joints_and_is_caught_past_the_limits(panda_lift):
    """The rest of the demonstration replayed at 3x: the joint speeds it needs are 3x the
    original's (the check sees the speed-up), which on this slow lift demonstration is still
    inside the Panda's limits; at 5x it is not, and the frames from the speed-up on are flagged."""
    state, model = panda_lift
    _, slow = _first(state, model)
    v3, fast = _first(np.concatenate([state[:START], state[START::3]]), model)
    ratio = fast.speed_ratio[START + 1:].max() / slow.speed_ratio[START + 1:].max()
    assert 2.4 < ratio < 3.6, ratio
    v5, _ = _first(np.concatenate([state[:START], state[START::5]]), model)
    assert not v5.feasible and v5.first_infeasible_frame >= START - 1, v5
    assert any("fast" in w or "accelerates" in w for w in v5.why), v5


def test_check_robot_writes_columns_and_verdicts_and_refuses_bad_input(lift_td_hd, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "td_checked"
    result = check_robot(CheckRobotConfig(root=lift_td_hd["td"], output_root=out))
    assert result["episodes"] == 3 and result["feasible_episodes"] == 3 and result["infeasible"] == {}, result
    table = LeRobotDataset("local/td_checked", root=out).hf_dataset.with_format("numpy")
    for key in ROBOT_COLUMNS:
        assert key in table.column_names, key
    assert np.asarray(table["label.robot_residual_mm"]).max() < 0.5
    assert np.asarray(table["label.robot_collision"]).sum() == 0
    record = json.loads((out / "meta" / "precise_labels.json").read_text())["robot_check"]
    assert record["robot"] == "panda" and record["task"] == "lift" and record["feasible_episodes"] == 3
    assert set(record["verdicts"]) == {"0", "1", "2"} and all(v["feasible"] for v in record["verdicts"].values())
    # refused by name, before any work, nothing written
    for kwargs, says in (({"root": tmp_path / "nowhere", "output_root": tmp_path / "a"}, "not a LeRobot dataset"),
                         ({"root": out, "output_root": tmp_path / "b"}, "already checked"),
                         ({"root": lift_td_hd["td"], "output_root": out}, "exists")):
        with pytest.raises((RobotCheckError, FileExistsError), match=says):
            check_robot(CheckRobotConfig(**kwargs))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with pytest.raises(RobotCheckError, match="--output_root is required"):
        CheckRobotConfig(root=lift_td_hd["td"])
    # the same robot as a user's MJCF file: the same verdicts, the file named as the robot
    mine = _panda_as_a_users_mjcf(tmp_path / "my_arm.xml")
    result = check_robot(CheckRobotConfig(root=lift_td_hd["td"], output_root=tmp_path / "mjcf_checked",
                                          check=RobotCheckConfig(**mine)))
    assert result["feasible_episodes"] == 3 and result["robot"] == str(tmp_path / "my_arm.xml"), result
    theirs = LeRobotDataset("local/mjcf_checked", root=tmp_path / "mjcf_checked").hf_dataset.with_format("numpy")
    np.testing.assert_allclose(np.asarray(theirs["label.robot_residual_mm"]), np.asarray(table["label.robot_residual_mm"]),
                               atol=1e-4)


def test_eval_labels_reports_the_robot_check_of_a_checked_dataset(lift_td_hd, tmp_path):
    from lerobot_precise_labels.labelling.evaluate import EvalLabelsConfig, eval_labels, format_report

    out = tmp_path / "hd_checked"
    check_robot(CheckRobotConfig(root=lift_td_hd["hd_labelled"], output_root=out, plots=False))
    report = eval_labels(EvalLabelsConfig(root=out, figures_dir=tmp_path / "fig", save=False))
    assert report["robot_check"] == {"robot": "panda", "episodes": 3, "feasible_episodes": 3, "infeasible": {}}
    assert "panda can follow 3 of 3 episodes" in format_report(report)


def test_the_margins_picture_marks_the_failing_frames(panda_lift, tmp_path):
    state, model = panda_lift
    far = state.copy()
    far[START:, 2] += 0.8
    cfg = RobotCheckConfig()
    margins = check_trajectory(model, far, 20.0, cfg)
    bad = [t for t, why in enumerate(margins.reasons(cfg)) if why]
    path = plot_margins(margins, cfg, bad, "planted", tmp_path / "m.png")
    assert path.stat().st_size > 5000 and bad[0] == START


def test_mix_leaves_out_the_episodes_the_robot_cannot_follow(lift_td_hd, tmp_path):
    from lerobot_precise_labels.mixing.mix import MixConfig, MixError, mix

    checked = tmp_path / "hd_checked"
    check_robot(CheckRobotConfig(root=lift_td_hd["hd_labelled"], output_root=checked, plots=False))
    sidecar = checked / "meta" / "precise_labels.json"
    record = json.loads(sidecar.read_text())
    assert record["robot_check"]["feasible_episodes"] == 3  # the iiwa's lift demonstrations suit the Panda
    record["robot_check"]["verdicts"]["1"]["feasible"] = False  # as if episode 1 reached too far
    sidecar.write_text(json.dumps(record))
    out = mix(MixConfig(td_root=None, td_episodes=0, hd_root=checked, hd_episodes=2, output_root=tmp_path / "mix",
                        hd_robot_feasible=True, images=False))
    assert out["hd_left_out_infeasible"] == 1
    picked = json.loads((tmp_path / "mix" / "meta" / "precise_labels.json").read_text())["mix"]["sources"]["hd"]
    assert picked["episodes"] == [0, 2]
    with pytest.raises(MixError, match=r"asked for 3 episodes, the source has 2 \(1 of its 3 episodes left out"):
        mix(MixConfig(td_root=None, td_episodes=0, hd_root=checked, hd_episodes=3, output_root=tmp_path / "m3",
                      hd_robot_feasible=True, images=False))
    with pytest.raises(MixError, match="needs a check-robot output"):
        mix(MixConfig(td_root=None, td_episodes=0, hd_root=lift_td_hd["hd_labelled"], hd_episodes=2,
                      output_root=tmp_path / "m4", hd_robot_feasible=True, images=False))
