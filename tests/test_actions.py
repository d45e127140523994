"""Action-label rules (labelling/rules/) against the Panda's real commanded setpoints.

The thresholds were measured first (docs/results/2026-12-15-executability.md) and are set a little above: on full
Lift Panda episodes controller_inverse lands ~1.0 mm (median) from the commanded setpoints,
the fitted rule ~1.1-1.2 mm on held-out episodes, ilc 0.58-1.08 mm per episode (from
0.78-1.55 for its start, controller_inverse), and the paper's next pose ~5.7 mm.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix, rotation_angle_deg
from lerobot_precise_labels.labelling.action_model import (
    FitActionModelConfig,
    fit_action_model,
    read_td_episodes,
)
from lerobot_precise_labels.labelling.episode import LabellerConfig, labels_from_ground_truth
from lerobot_precise_labels.labelling.rules import (
    MODEL_FORMAT,
    ActionRuleConfig,
    ControllerInverseConfig,
    FittedConfig,
    GripperLeads,
    IlcConfig,
    NextPoseConfig,
    WindowModel,
    refine_by_ilc,
    rule_from_record,
    setpoints,
)


@pytest.fixture(scope="module")
def panda_td(tmp_path_factory):
    """5 full Lift TD episodes (Panda), converted without the rig views."""
    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    d = tmp_path_factory.mktemp("actions")
    src = d / "lift_panda.hdf5"
    generate(GenerateConfig(task="lift", robot="panda", episodes=5, seed=3, output=src, workers=2), show_progress=False)
    convert(ConvertConfig(input=src, output_root=d / "td", repo_id="local/actions_td", role="td",
                          reconstruction_views=False, workers=2), show_progress=False)
    return d / "td"


def _errors(episodes, rule):
    pos, rot = [], []
    for ep in episodes:
        gp, gr = setpoints(ep.pos_m, ep.rot, rule)
        pos.append(np.linalg.norm(gp - ep.goal_pos_m, axis=1) * 1000)
        rot.append(rotation_angle_deg(gr, ep.goal_rot))
    return np.concatenate(pos), np.concatenate(rot)


def test_controller_inverse_recovers_the_setpoints_of_an_ideal_pd_loop():
    """A unit-mass PD loop with the setpoint held for 25 substeps of 2 ms: the inverse must
    return the setpoints it was driven by (no simulator, so only the formula is tested)."""
    kp, zeta, hz, sub = 150.0, 1.0, 20.0, 25
    kd, h = 2 * zeta * np.sqrt(kp), 1.0 / (hz * sub)
    rng = np.random.default_rng(0)
    T = 200
    goal = np.cumsum(np.cumsum(rng.normal(0, 2e-4, (T, 3)), axis=0), axis=0)  # smooth, curving path
    x, v, xs = np.zeros(3), np.zeros(3), []
    for g in goal:
        xs.append(x.copy())
        for _ in range(sub):  # semi-implicit Euler, as MuJoCo integrates
            v = v + h * (kp * (g - x) - kd * v)
            x = x + h * v
    xs = np.array(xs)
    rot = np.repeat(np.eye(3)[None], T, axis=0)
    rule = ControllerInverseConfig(kp=kp, damping_ratio=zeta, control_freq_hz=hz)
    gp, _ = setpoints(xs, rot, rule)
    inner = slice(5, T - 5)  # the window runs past the ends there
    err_mm = np.linalg.norm(gp[inner] - goal[inner], axis=1) * 1000
    lag_mm = np.linalg.norm(xs[inner] - goal[inner], axis=1) * 1000
    assert np.median(err_mm) < 0.05 * np.median(lag_mm), (np.median(err_mm), np.median(lag_mm))


def test_rules_against_the_pandas_commanded_setpoints(panda_td):
    episodes = read_td_episodes(panda_td)
    pos_inv, rot_inv = _errors(episodes, ControllerInverseConfig())
    pos_next, _ = _errors(episodes, NextPoseConfig(frames=1))
    assert np.median(pos_inv) < 1.5 and np.percentile(pos_inv, 95) < 7.0, (np.median(pos_inv),
                                                                            np.percentile(pos_inv, 95))
    assert np.median(rot_inv) < 0.3, np.median(rot_inv)
    # the paper's rule is several times further from what the robot was told
    assert np.median(pos_next) > 3 * np.median(pos_inv), (np.median(pos_next), np.median(pos_inv))


def test_ilc_brings_the_simulated_arm_onto_the_trajectory_and_nearer_the_commands(panda_td):
    """On the Panda's own Lift episodes (real simulator): each episode's free-space tracking p95
    falls to under half its start (measured 0.26-0.35x over 4 passes), and the refined setpoints
    land nearer the commanded ones than controller_inverse's (per episode, medians 0.58-1.08 mm
    against 0.78-1.55 mm)."""
    from lerobot_precise_labels.sim.free_space import close_arms

    rule = IlcConfig()
    ilc_err, start_err = [], []
    try:
        for ep in read_td_episodes(panda_td):
            state = np.concatenate([ep.pos_m, rot6d_from_matrix(ep.rot), np.full((len(ep.pos_m), 1), 0.08)], axis=1)
            start = labels_from_ground_truth(state, LabellerConfig(action=ControllerInverseConfig())).action
            refined, passes = refine_by_ilc(start.astype(np.float64), ep.pos_m, ep.rot, rule)
            assert len(passes) == rule.iterations + 1
            assert passes[-1].position_mm_p95 < 0.5 * passes[0].position_mm_p95, passes
            assert passes[-1].rotation_deg_median < passes[0].rotation_deg_median, passes
            ilc_err.append(np.linalg.norm(refined[:, :3] - ep.goal_pos_m, axis=1) * 1000)
            start_err.append(np.linalg.norm(start[:, :3] - ep.goal_pos_m, axis=1) * 1000)
    finally:
        close_arms()
    ilc_med, start_med = np.median(np.concatenate(ilc_err)), np.median(np.concatenate(start_err))
    assert ilc_med < 0.8 * start_med, (ilc_med, start_med)


def test_ilc_leaves_the_frames_with_the_gripper_closed_alone(panda_td):
    """A held object may be in contact, which free space cannot know: those setpoints stay
    controller_inverse's, bit for bit, while the others move."""
    from lerobot_precise_labels.sim.free_space import close_arms

    ep = read_td_episodes(panda_td)[0]
    pos, rot = ep.pos_m[:60], ep.rot[:60]
    state = np.concatenate([pos, rot6d_from_matrix(rot), np.full((60, 1), 0.08)], axis=1)
    start = labels_from_ground_truth(state, LabellerConfig(action=ControllerInverseConfig())).action.astype(np.float64)
    start[:, 9] = np.where(np.arange(60) < 30, -1.0, 1.0)  # open, then closed
    try:
        refined, _ = refine_by_ilc(start, pos, rot, IlcConfig(iterations=2))
    finally:
        close_arms()
    np.testing.assert_array_equal(refined[30:], start[30:])
    assert np.abs(refined[:30, :3] - start[:30, :3]).max() > 1e-4


def test_fitted_rule_on_held_out_td_episodes(panda_td, tmp_path):
    out = tmp_path / "model.json"
    result = fit_action_model(FitActionModelConfig(td_root=panda_td, output=out, held_out_fraction=0.4))
    assert result["held_out_episodes"] == 2 and result["train_episodes"] == 3
    held = result["held_out"]
    assert held["fitted"]["position_mm"]["median"] < 1.8, held
    assert held["fitted"]["position_mm"]["p95"] < 8.0, held
    assert held["fitted"]["position_mm"]["median"] < 0.5 * held["next_pose_1"]["position_mm"]["median"], held
    assert held["gripper_agreement"] >= 0.97, held
    model = WindowModel.load(out)
    assert model.held_out == held and set(model.fitted_on["episodes"]).isdisjoint(held["episodes"])
    # the fingers start closing the frame after the command; lift has no release, so its lead stays
    # the default (a tie over every release lead must not pick 0)
    assert model.gripper_leads() == GripperLeads(1, GripperLeads.release_frames), model.fitted_on
    by_release = model.fitted_on["gripper_agreement_by_release_lead"]
    assert len({v for k, v in by_release.items() if k != "0"}) == 1 and by_release["5"] == 1.0, by_release
    # the model is a label rule: applied to the held-out episodes' states it gives those errors
    episodes = {ep.index: ep for ep in read_td_episodes(panda_td)}
    pos, _ = _errors([episodes[i] for i in held["episodes"]], FittedConfig(model=out))
    assert abs(np.median(pos) - held["fitted"]["position_mm"]["median"]) < 1e-3


def test_fit_refuses_datasets_whose_actions_are_not_commands(lift_td_hd, tmp_path):
    for key in ("hd", "hd_labelled"):
        with pytest.raises(ValueError, match="human demonstrations"):
            fit_action_model(FitActionModelConfig(td_root=lift_td_hd[key], output=tmp_path / "m.json"))
    with pytest.raises(ValueError, match="not a LeRobot dataset"):
        fit_action_model(FitActionModelConfig(td_root=tmp_path, output=tmp_path / "m.json"))
    assert not (tmp_path / "m.json").exists()


def test_a_fitted_rule_needs_its_model(tmp_path):
    with pytest.raises(ValueError, match="needs --labeller.action.model"):
        LabellerConfig(action=FittedConfig())
    with pytest.raises(FileNotFoundError, match="no such file"):
        LabellerConfig(action=FittedConfig(model=tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not an action model"):
        still = np.tile([0.0, 0.0, 1.0, 1, 0, 0, 0, 1, 0, 0.08], (3, 1))
        labels_from_ground_truth(still, LabellerConfig(action=FittedConfig(model=bad)))


def test_records_and_models_from_before_the_release_lead_keep_one_lead(tmp_path):
    """Labels made when one lead served both directions are remade with that lead, not the new default."""
    old = rule_from_record({"type": "next_pose", "frames": 1, "gripper_lead_frames": 2})
    assert (old.gripper_lead_frames, old.gripper_release_lead_frames) == (2, 2)
    assert old.gripper_leads() == GripperLeads(2, 2)
    model = {"format": MODEL_FORMAT, "offsets": [1], "position_weights": [1.0], "rotation_weights": [1.0],
             "position_bias_m": [0.0, 0.0, 0.0], "gripper_lead_frames": 3}
    (tmp_path / "old.json").write_text(json.dumps(model))
    assert FittedConfig(model=tmp_path / "old.json").gripper_leads() == GripperLeads(3, 3)
    with pytest.raises(ValueError, match="gripper_release_lead_frames must be >= 0"):
        NextPoseConfig(gripper_release_lead_frames=-1).validate()


@pytest.mark.parametrize("rule", [NextPoseConfig(frames=3, gripper_lead_frames=2, gripper_release_lead_frames=3),
                                  ControllerInverseConfig(smoothing_window_frames=10, kp=120.0),
                                  IlcConfig(iterations=2, gain=0.5)])
def test_rule_parameters_round_trip_through_the_dataset_meta(lift_td_hd, tmp_path, rule):
    from lerobot_precise_labels.contract import SIDECAR
    from lerobot_precise_labels.hub import card_description
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset

    out = tmp_path / "labelled"
    label_dataset(LabelConfig(input_root=lift_td_hd["hd"], output_root=out, oracle=True,
                              labeller=LabellerConfig(action=rule)), show_progress=False)
    meta = json.loads((out / SIDECAR).read_text())["labelling"]
    assert meta["action_rule"]["type"] == rule.type
    assert rule_from_record(meta["action_rule"]) == rule
    assert LabellerConfig.from_record(meta["labeller"]).action == rule
    card = card_description(out)
    expected = {"next_pose": "pose at t+3", "controller_inverse": "kp 120.0",
                "ilc": "2 passes of iterative learning control"}[rule.type]
    assert expected in card, card
    # the per-episode summary records each ilc pass's free-space tracking error (nothing for a filter)
    summary = json.loads((out / "meta" / "label_summary.json").read_text())
    for row in summary:
        passes = row.get("action_refinement_passes")
        if not rule.simulates_arm:
            assert passes is None, row
            continue
        assert len(passes) == rule.iterations + 1, row
        assert passes[-1]["position_mm_p95"] < passes[0]["position_mm_p95"], row
        assert all(p["position_mm_median"] > 0 and p["rotation_deg_median"] >= 0 for p in passes), row


def test_rules_are_draccus_choices():
    import draccus

    from lerobot_precise_labels.labelling.transform import LabelConfig

    cfg = draccus.parse(LabelConfig, args=["--labeller.action.type=next_pose", "--labeller.action.frames=4"])
    assert cfg.labeller.action == NextPoseConfig(frames=4)
    cfg = draccus.parse(LabelConfig, args=["--labeller.action.smoothing_window_frames=12"])  # refines the default
    assert cfg.labeller.action == ControllerInverseConfig(smoothing_window_frames=12)
    assert set(ActionRuleConfig.get_known_choices()) == {"next_pose", "controller_inverse", "fitted", "ilc"}
    cfg = draccus.parse(LabelConfig, args=["--labeller.action.type=ilc", "--labeller.action.iterations=2"])
    assert cfg.labeller.action == IlcConfig(iterations=2)
    with pytest.raises(ValueError, match="even"):
        ControllerInverseConfig(smoothing_window_frames=7).validate()
    with pytest.raises(ValueError, match="gain must be in"):
        IlcConfig(gain=1.5).validate()
    with pytest.raises(ValueError, match="iterations must be >= 1"):
        IlcConfig(iterations=0).validate()


def test_the_last_frames_repeat_the_final_pose():
    """At an episode's end the window runs past the last frame: a resting tool's setpoint is its pose."""
    T = 30
    true = np.zeros((T, 10))
    true[:, 0] = np.concatenate([np.linspace(0, 0.1, 20), np.full(10, 0.1)])
    true[:, 3:9] = [1, 0, 0, 0, 1, 0]
    true[:, 9] = 0.08
    for rule in (NextPoseConfig(frames=4), ControllerInverseConfig()):
        action = labels_from_ground_truth(true, LabellerConfig(action=rule)).action
        np.testing.assert_allclose(action[-3:, 0], 0.1, atol=1e-6)
        R = matrix_from_rot6d(action[:, 3:9])
        assert rotation_angle_deg(R, np.eye(3)[None]).max() < 1e-3


def test_an_hd_lift_episode_labelled_with_the_default_rule_replays_on_the_panda(tmp_path):
    """The whole chain: an iiwa demonstration, rendered, labelled from RGB-D with the default
    rule, then its actions played open loop on the Panda from the same scene."""
    import h5py
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.envs.gym_env import RobosuitePreciseEnv
    from lerobot_precise_labels.labelling.rules import DEFAULT_RULE
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    src = tmp_path / "lift_iiwa.hdf5"
    generate(GenerateConfig(task="lift", robot="iiwa", episodes=1, seed=5, output=src, reconstruction_size_px=128),
             show_progress=False)
    with h5py.File(src) as f:
        scene_seed = int(f["data/demo_0"].attrs["scene_seed"])
    convert(ConvertConfig(input=src, output_root=tmp_path / "hd", repo_id="local/replay_hd", role="hd", workers=2),
            show_progress=False)
    label_dataset(LabelConfig(input_root=tmp_path / "hd", output_root=tmp_path / "labelled"), show_progress=False)
    table = LeRobotDataset("local/replay_hd", root=tmp_path / "labelled").hf_dataset.with_format("numpy")
    actions = np.asarray(table["action"])
    assert LabellerConfig().action.type == DEFAULT_RULE
    env = RobosuitePreciseEnv(task="lift", robot="panda", obs_type="environment_state_agent_pos",
                              render_mode=None)
    try:
        env.reset(seed=scene_seed)
        success = False
        for t in range(env._max_episode_steps):
            _, _, success, truncated, _ = env.step(actions[min(t, len(actions) - 1)])
            if success or truncated:
                break
    finally:
        env.close()
    assert success, f"not lifted after {t + 1} steps ({len(actions)} labelled frames)"
    assert t + 1 <= len(actions), (t + 1, len(actions))  # no slower than the demonstration


@pytest.mark.parametrize("robot", ["panda", "iiwa"])
def test_the_controller_gains_table_matches_robosuites_controller_config(robot):
    """The default rule reads each arm's gains from the contract's table (no simulator import at
    label time); they must be what robosuite's controller config gives the rollout env."""
    import subprocess
    import sys

    from lerobot_precise_labels.contract import controller_gains
    from lerobot_precise_labels.sim.factory import robosuite_controller_gains

    g = robosuite_controller_gains(robot)
    assert controller_gains(robot) == g
    code = ("import sys\nfrom lerobot_precise_labels.labelling.rules import ControllerInverseConfig\n"
            f"r = ControllerInverseConfig(robot={robot!r}).resolved()\n"
            "print(r.kp, r.damping_ratio, r.control_freq_hz, 'robosuite' in sys.modules, 'mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == [str(g.kp), str(g.damping_ratio), str(g.control_freq_hz), "False", "False"]


def test_a_rule_is_one_registered_class_and_every_part_of_the_chain_finds_it(tmp_path):
    """Adding an action rule is one module holding one registered class (labelling/rules/ imports
    every module it holds): this one, defined here, becomes a `label` choice, labels a trajectory,
    describes itself on the dataset card and is run by the executability benchmark, with no other
    file touched."""
    import sys
    from dataclasses import dataclass
    from pathlib import Path

    import draccus

    from lerobot_precise_labels.hub import action_rule_sentence
    from lerobot_precise_labels.labelling.rules import WindowFilter, benchmark_rules
    from lerobot_precise_labels.labelling.transform import LabelConfig

    @ActionRuleConfig.register_subclass("hold_pose_for_test")
    @dataclass
    class HoldPose(ActionRuleConfig):
        """action[t] = pose at t (a robot told to stay where it is)."""

        def window_filter(self) -> WindowFilter:
            return WindowFilter(offsets=[1], position_weights=[0.0], rotation_weights=[0.0])

        def describe(self) -> str:
            return "the estimated pose at t itself"

    try:
        cfg = draccus.parse(LabelConfig, args=["--labeller.action.type=hold_pose_for_test"])
        assert isinstance(cfg.labeller.action, HoldPose)
        true = np.zeros((20, 10))
        true[:, 0] = np.linspace(0.0, 0.1, 20)
        true[:, 3:9] = [1, 0, 0, 0, 1, 0]
        true[:, 9] = 0.08
        action = labels_from_ground_truth(true, LabellerConfig(action=HoldPose())).action
        np.testing.assert_allclose(action[:, :9], true[:, :9], atol=1e-6)
        assert action_rule_sentence(HoldPose().to_record()) == "the estimated pose at t itself"
        assert "hold_pose_for_test" in benchmark_rules(tmp_path / "model.json")
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
        try:
            from executability import rule_configs
        finally:
            sys.path.pop(0)
        assert isinstance(rule_configs(tmp_path / "model.json")["hold_pose_for_test"], HoldPose)
    finally:
        ActionRuleConfig.get_known_choices().pop("hold_pose_for_test")


def test_every_module_of_the_rules_package_registers_its_rule():
    """The package finds its rules by listing its own modules: each rule module registers one rule
    whose class lives there, and the built-in set is what the docs name."""
    import importlib
    import pkgutil

    import lerobot_precise_labels.labelling.rules as rules

    modules = {m.name for m in pkgutil.iter_modules(rules.__path__)} - {"base", "window"}
    registered = {name: cls.__module__.rsplit(".", 1)[-1] for name, cls in ActionRuleConfig.get_known_choices().items()}
    assert set(registered.values()) == modules, registered
    assert registered == {"next_pose": "next_pose", "controller_inverse": "controller_inverse", "fitted": "fitted",
                          "ilc": "ilc"}
    for name, cls in ActionRuleConfig.get_known_choices().items():
        rule = cls(model=None) if cls.needs_action_model else cls()
        assert cls.describe is not ActionRuleConfig.describe, name
        assert cls.window_filter is not ActionRuleConfig.window_filter, name
        if not cls.needs_action_model:
            assert isinstance(rule.describe(), str) and rule.describe()
        importlib.import_module(cls.__module__)
