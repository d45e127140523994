"""Every benchmark parses its flags as the package's commands do (benchmarks/flags.py, draccus):
defaults without flags, ``--key=value``, ``--config_path``, ``--help``, and errors that name the
script and the flag."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import BENCHMARKS, load_benchmark

HELPERS = {"flags.py", "intervals.py", "stagebook.py"}  # modules the benchmarks import, not benchmarks
SCRIPTS = sorted(p for p in BENCHMARKS.glob("*.py") if p.name not in HELPERS)


@pytest.fixture(autouse=True)
def _libraries_left_as_they_are(monkeypatch):
    """``flags.parse`` installs the console filters (tested in a fresh interpreter below); in this
    process they would outlive the test."""
    from lerobot_precise_labels.compat import VERBOSE_ENV

    monkeypatch.setenv(VERBOSE_ENV, "1")


def _load(path: Path):
    module = load_benchmark(path)
    flags = sys.modules["flags"]
    configs = [v for v in vars(module).values()
               if dataclasses.is_dataclass(v) and isinstance(v, type) and v.__module__ == module.__name__
               and v.__name__.endswith("Config")]
    assert len(configs) == 1, f"{path.name}: one flags dataclass expected, found {configs}"
    return flags, configs[0]


def test_every_benchmark_is_covered():
    assert len(SCRIPTS) == 18 and all("argparse" not in p.read_text() for p in SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_flags_parse_like_the_commands(script, tmp_path, monkeypatch, capsys):
    flags, config = _load(script)
    defaults = flags.parse(config, [])
    assert defaults == config()
    int_field = next(f for f in dataclasses.fields(config) if f.type in ("int", int))
    assert getattr(flags.parse(config, [f"--{int_field.name}=7"]), int_field.name) == 7
    # a config file, with a flag overriding it
    cfg_file = tmp_path / "flags.yaml"
    cfg_file.write_text(f"{int_field.name}: 3\n")
    assert getattr(flags.parse(config, [f"--config_path={cfg_file}"]), int_field.name) == 3
    assert getattr(flags.parse(config, [f"--config_path={cfg_file}", f"--{int_field.name}=5"]), int_field.name) == 5
    monkeypatch.setattr(sys, "argv", [str(script)])
    with pytest.raises(SystemExit) as bad:
        flags.parse(config, [f"--{int_field.name}=many"])
    assert str(bad.value) == f"{script.name}: error: `{int_field.name}`: Couldn't parse 'many' into an int"
    with pytest.raises(SystemExit):
        flags.parse(config, ["--no_such_flag=1"])
    assert "unrecognized arguments: --no_such_flag=1" in capsys.readouterr().err


def test_booleans_and_validation(monkeypatch):
    flags, executability = _load(BENCHMARKS / "executability.py")
    assert flags.parse(executability, ["--markdown=true", "--tasks=lift,square"]).markdown is True
    _, policy = _load(BENCHMARKS / "policy_lowdim.py")
    assert flags.parse(policy, ["--task=square", "--steps=300"]).steps == 300
    with pytest.raises(SystemExit, match=r"policy_lowdim.py: error: --task=bogus: choose from coffee_d1, lift, square, stack, "
                       r"threading_d0, three_piece_assembly_d0"):
        monkeypatch.setattr(sys, "argv", ["policy_lowdim.py"])
        flags.parse(policy, ["--task=bogus"])
    # held-out blocks: consecutive seed ranges after the training-time evaluation's 50 scenes
    assert flags.parse(policy, []).heldout_sizes() == ()
    assert flags.parse(policy, ["--heldout_rollouts=100"]).heldout_sizes() == (100,)
    sizes = flags.parse(policy, ["--heldout_rollouts=100,400"]).heldout_sizes()
    pl = sys.modules["bench_policy_lowdim"]
    assert pl.heldout_blocks(1050, sizes) == [(1050, 100), (1150, 400)]
    for bad in ("-1", "100,0", "many"):
        with pytest.raises(SystemExit, match=rf"--heldout_rollouts={bad}: numbers of scenes"):
            flags.parse(policy, [f"--heldout_rollouts={bad}"])


def test_executability_rows_subset_and_its_verdict():
    """``--rows`` picks rows by name or prefix, refuses unknown ones and a run without the
    reference; the verdict covers only the HD rules that ran and names the others."""
    _load(BENCHMARKS / "executability.py")
    ex = sys.modules["bench_executability"]
    assert ex.requested_rows("") == ex.ROWS_EXPECTED
    picked = ex.requested_rows("hd/,td_setpoints")
    assert picked == ("td_setpoints", *(f"hd/{r}" for r in ex.RULES))
    with pytest.raises(SystemExit, match=r"unknown row\(s\) \['hd/bogus'\]"):
        ex.requested_rows("td_setpoints,hd/bogus")
    with pytest.raises(SystemExit, match="td_setpoints is the reference"):
        ex.requested_rows("hd/")

    def row(outcomes, steps):
        k = sum(outcomes)
        return {"success": k / len(outcomes), "n": len(outcomes), "wilson95": ex.wilson(k, len(outcomes)),
                "outcomes": outcomes, "scene_seeds": list(range(len(outcomes))), "steps_over_demo": steps}

    def both(outcomes, steps, err_mm=0.0):
        return {"open": row(outcomes, steps), "closed": row(outcomes, steps), "setpoint_error_mm": {"median": err_mm}}

    result = {"rows": {"td_setpoints": both([1, 1, 1, 1], 1.0), "hd/next_pose_4": both([1, 1, 1, 1], 1.05, 3.0),
                       "hd/ilc": both([1, 1, 1, 0], 1.0, 1.0)}}
    v = ex.verdict(result)
    assert v["rules_not_run"] == ["controller_inverse", "fitted", "next_pose_1"]  # the registry's order
    assert v["rules_meeting_target"] == ["next_pose_4"] and v["best_hd_rule"] == "next_pose_4"
    ilc = v["per_rule"]["ilc"]["closed"]
    assert ilc["success_gap_points"] == -25.0 and ilc["gap_inside_noise"] is True
    assert ilc["paired"] == {"scenes": 4, "only_reference": 1, "only_this_row": 0, "p_two_sided": 1.0,
                             "difference_ci95": (-0.6994, 0.2808)}  # -25 points, wide at 4 scenes
    assert v["perfect_labels_meet_target"] is None  # no hd_commanded row was run
    # the iiwa's own setpoints missing the target: the embodiment's gap, named as such
    gapped = {"rows": {**result["rows"], "hd_commanded": both([1, 1, 0, 0], 1.0)}}
    assert ex.verdict(gapped)["perfect_labels_meet_target"] is False
    gapped["rows"]["hd_commanded"] = both([1, 1, 1, 1], 1.08)
    assert ex.verdict(gapped)["perfect_labels_meet_target"] is True
    # across tasks: the rule meeting the target on the most tasks, among the rules run on all of them
    other = {"task": "b", "rows": {"td_setpoints": both([1, 1], 1.0), "hd/next_pose_4": both([1, 0], 1.0, 3.0),
                                   "hd/ilc": both([1, 1], 1.0, 1.0)}}
    result["task"], result["verdict"] = "a", v
    other["verdict"] = ex.verdict(other)
    summary = ex.across_tasks([result, other])
    assert summary["meets_target_on"]["next_pose_4"] == ["a"] and summary["meets_target_on"]["ilc"] == ["b"]
    assert summary["most_tasks"] == "ilc" and summary["tasks_run"]["fitted"] == 0  # tie: lower setpoint error
    assert summary["most_tasks_resolved_against"] == {"next_pose_4": []}  # 1 of 2 or 4 scenes: noise
    # a rule run on no task has no median error: null, so the printed JSON is JSON (no Infinity)
    assert summary["median_setpoint_error_mm"]["fitted"] is None
    json.loads(json.dumps(summary, allow_nan=False))


def test_action_precision_phases_and_linear_floor():
    """The phases come from the gripper command alone; the floor recovers a linear law exactly
    and reports a known error in millimetres."""
    _load(BENCHMARKS / "action_precision.py")
    ap = sys.modules["bench_action_precision"]
    grip = np.array([-1] * 30 + [1] * 40 + [-1] * 10, dtype=float)  # closes at 30, opens at 70
    ph = ap.phases(grip, 20)
    assert list(ph[:10]) == ["rest"] * 10 and set(ph[10:30]) == {"grasp"} and set(ph[30:50]) == {"rest"}
    assert set(ph[50:70]) == {"release"} and set(ph[70:]) == {"rest"}
    assert set(ap.phases(-np.ones(5), 20)) == {"rest"}  # never closes
    assert list(ap.phases(np.array([1.0, 1, -1]), 1)) == ["rest", "release", "rest"]  # closed from frame 0
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(size=(200, 4)), np.ones((200, 1))], axis=1)
    y = x @ rng.normal(size=(5, 3)) * 0.01
    assert ap.linear_floor(x[:150], y[:150], x[150:], y[150:])["median"] < 0.01  # exact law: ~0 mm
    shifted = y[150:] + np.array([0.003, 0.004, 0.0])  # 5 mm off horizontally
    assert ap.linear_floor(x[:150], y[:150], x[150:], shifted) == {"median": 5.0, "p90": 5.0}
    with pytest.raises(SystemExit, match="must be at least 1"):
        ap_flags = sys.modules["flags"]
        ap_flags.parse(ap.ActionPrecisionConfig, ["--samples=0"])


def test_help_lists_every_flag_with_its_comment():
    out = subprocess.run([sys.executable, str(BENCHMARKS / "labeling.py"), "--help"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    for flag in ("--tasks", "--max_frames", "--rigs", "--calibration_error_mm", "--config_path"):
        assert flag in out.stdout
    assert "cores the timed loop may use (default: 1)" in " ".join(out.stdout.split())


def test_parse_quiets_the_libraries_as_the_commands_do():
    """A benchmark's console shows no per-episode "Map" bars: after ``parse``, HF datasets' bars
    are off and LeRobot's merge bars are built disabled (compat/lerobot_bars_quiet.py)."""
    code = (f"import sys; sys.path.insert(0, {str(BENCHMARKS)!r}); import flags, dataclasses\n"
            "@dataclasses.dataclass\nclass C:\n    n: int = 1\n"
            "flags.parse(C, [])\n"
            "import datasets, lerobot.datasets.aggregate as agg\n"
            "print(datasets.is_progress_bar_enabled(), agg.tqdm.tqdm(range(2)).disable)")
    env = {k: v for k, v in os.environ.items() if k != "LEROBOT_PRECISE_LABELS_VERBOSE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]


def test_embodiment_gap_summary_ranks_failures_against_successes(monkeypatch, tmp_path):
    """The summary's ``auc``: 1 when every failing scene is worse than every success, 0.5 for no
    separation, ties half; nearness to the base and joint margin count as worse when smaller."""
    _load(BENCHMARKS / "embodiment_gap.py")
    eg = sys.modules["bench_embodiment_gap"]
    assert eg.auc([5.0, 6.0], [1.0, 2.0]) == 1.0
    assert eg.auc([1.0, 2.0], [5.0, 6.0]) == 0.0
    assert eg.auc([2.0], [2.0]) == 0.5
    assert eg.auc([], [1.0]) is None

    def scene(success, gap, dep, reach, margin):
        return {"success": success, "max_in_hand_gap_mm": gap, "max_tool_departure_mm": dep,
                "nearest_object_to_base_m": reach, "min_joint_margin_deg": margin}

    scenes = [scene(False, 8.0, 60.0, 0.30, 2.0), scene(False, 5.0, 20.0, 0.50, 30.0),
              scene(True, 1.0, 10.0, 0.40, 10.0), scene(True, 2.0, 30.0, 0.60, 26.0)]
    s = eg.summarise(scenes)
    assert (s["scenes"], s["successes"]) == (4, 2)
    assert s["max_in_hand_gap_mm"]["auc_failed_worse"] == 1.0
    assert s["max_in_hand_gap_mm"]["failed"] == {"median": 6.5, "range": [5.0, 8.0]}
    assert s["max_tool_departure_mm"]["auc_failed_worse"] == 0.75
    # nearer the base is worse: 0.30 beats both successes, 0.50 only 0.60
    assert s["nearest_object_to_base_m"]["auc_failed_worse"] == 0.75
    assert s["min_joint_margin_deg"]["auc_failed_worse"] == 0.5
    # a task without a grasp has no in-hand gap; its scenes still summarise
    s = eg.summarise([scene(False, None, 1.0, 0.4, 10.0), scene(True, None, 1.0, 0.4, 10.0)])
    assert s["max_in_hand_gap_mm"]["auc_failed_worse"] is None
    # the in-hand gap's parts: horizontal / vertical as the tool points at the placing, and the
    # held body's rotation in the hand
    def frame(body_pos, yaw_deg):
        c, n = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        return (np.zeros(3), np.eye(3), np.array([body_pos]), np.array([[[c, -n, 0], [n, c, 0], [0, 0, 1]]]))

    demo, replay = frame([0.0, 0.0, 0.1], 0.0), frame([0.003, 0.004, 0.102], 10.0)
    assert eg._in_hand_gap_parts(demo, replay, 0, np.eye(3)) == {
        "in_hand_gap_horizontal_mm": 5.0, "in_hand_gap_vertical_mm": 2.0, "in_hand_rotation_gap_deg": 10.0}
    tool_on_its_side = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # 90 deg about x: tool z is world -y
    parts = eg._in_hand_gap_parts(demo, replay, 0, tool_on_its_side)
    assert (parts["in_hand_gap_horizontal_mm"], parts["in_hand_gap_vertical_mm"]) == (3.61, 4.0)
    # --correct_in_hand: the tool-frame shift D with D * H_panda = H_demo puts the body, held as
    # the Panda holds it, where the demonstrator's hand put it
    from scipy.spatial.transform import Rotation

    from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix

    rots = Rotation.from_rotvec([[0.0, 0.0, 0.3], [0.1, -0.2, 0.05], [0.0, 0.4, 0.0]]).as_matrix()
    tool_d, tool_p = (np.array([0.1, 0.2, 0.9]), rots[0]), (np.array([0.12, 0.18, 0.93]), rots[1])
    hand_d, hand_p = (np.array([0.0, 0.01, 0.1]), np.eye(3)), (np.array([0.004, 0.0, 0.095]), rots[2])

    def holding(tool, hand):
        return (tool[0], tool[1], np.array([tool[0] + tool[1] @ hand[0]]), np.array([tool[1] @ hand[1]]))

    d_pos, d_rot = eg._in_hand_correction(holding(tool_d, hand_d), holding(tool_p, hand_p), 0)
    np.testing.assert_allclose(d_pos + d_rot @ hand_p[0], hand_d[0], atol=1e-12)
    np.testing.assert_allclose(d_rot @ hand_p[1], hand_d[1], atol=1e-12)
    setpoint = np.concatenate([tool_d[0], rot6d_from_matrix(tool_d[1]), [1.0]])
    moved = eg._corrected(setpoint, (d_pos, d_rot))
    # a tool at the corrected setpoint, holding the body as the Panda does, puts it where the demo had it
    body = moved[:3] + matrix_from_rot6d(moved[3:9]) @ hand_p[0]
    np.testing.assert_allclose(body, tool_d[0] + tool_d[1] @ hand_d[0], atol=1e-12)
    assert moved[9] == 1.0
    scenes[0]["max_in_hand_gap_horizontal_mm"] = 7.0
    scenes[2]["max_in_hand_gap_horizontal_mm"] = 1.0
    s = eg.summarise(scenes)  # a diagnostic a scene lacks is left out of its class, not an error
    assert s["max_in_hand_gap_horizontal_mm"]["auc_failed_worse"] == 1.0
    assert s["max_in_hand_gap_horizontal_mm"]["failed"]["range"] == [7.0, 7.0]
    # unknown demonstrations or actions are refused before anything is read or generated
    monkeypatch.syspath_prepend(str(BENCHMARKS))  # as when the script runs: it imports executability
    for argv, message in ((["--demos=robot"], "--demos must be one of"), (["--actions=pose"], "--actions must be")):
        monkeypatch.setattr(sys, "argv", ["embodiment_gap.py", *argv, f"--workdir={tmp_path}"])
        with pytest.raises(SystemExit, match=message):
            eg.main()
    assert not any(tmp_path.iterdir())
    # --against: the earlier run must have replayed the same file's demonstrations
    runs = {"demo_0": True, "demo_1": False, "demo_2": False}
    source = tmp_path / "three_piece_assembly_d0" / "hd_iiwa.hdf5"
    earlier = tmp_path / "earlier.json"
    earlier.write_text(json.dumps({"source": str(source), "scenes": [{"demo": d, "success": ok} for d, ok in runs.items()]}))
    assert eg.read_against(earlier, source, list(runs)) == runs
    now = [{"demo": "demo_0", "success": True}, {"demo": "demo_1", "success": True}, {"demo": "demo_2", "success": True}]
    paired = eg.paired_against(now, runs, earlier)
    assert (paired["only_this_run"], paired["only_against"], paired["p_two_sided"]) == (2, 0, 0.5)
    low, high = paired["difference_ci95"]
    assert low < 2 / 3 < high and high <= 1.0  # 3 of 3 against 1 of 3: +67 points, wide at 3 scenes
    assert paired["gained"] == ["demo_1", "demo_2"] and paired["lost"] == []
    with pytest.raises(SystemExit, match="replayed .*hd_iiwa.hdf5, not .*td_panda.hdf5"):
        eg.read_against(earlier, source.with_name("td_panda.hdf5"), list(runs))
    with pytest.raises(SystemExit, match="not the 2 of"):
        eg.read_against(earlier, source, ["demo_0", "demo_1"])
    earlier.write_text("{}")
    with pytest.raises(SystemExit, match="not an embodiment_gap.py JSON"):
        eg.read_against(earlier, source, list(runs))
    monkeypatch.setattr(sys, "argv", ["embodiment_gap.py", f"--workdir={tmp_path}", f"--against={tmp_path / 'none.json'}"])
    with pytest.raises(SystemExit, match="none.json: no such file"):
        eg.main()


def test_paired_outcomes_from_lerobots_training_log(tmp_path):
    """policy_lowdim reads each evaluation's scene-by-scene outcomes from the line LeRobot's
    training loop logs (the same eval_policy_all result, formatted as lerobot_train.py does), and
    the paired sign test is exact: 6 scenes won by one arm and none by the other give p = 2/2^6."""
    import inspect
    import logging

    from lerobot.scripts import lerobot_eval

    # read, not imported: importing the training script would set up its logging in this process
    source = Path(importlib.util.find_spec("lerobot.scripts.lerobot_train").origin).read_text()
    # the two lines parse_log keys on; a LeRobot that logs them otherwise must fail here
    assert 'logging.info(f"Eval policy at step {step}")' in source
    assert 'logging.info("Suite %s aggregated: %s", suite, suite_info)' in source
    assert set(inspect.get_annotations(lerobot_eval.TaskMetrics)) >= {"successes"}
    _load(BENCHMARKS / "policy_lowdim.py")
    pl = sys.modules["bench_policy_lowdim"]
    outcomes = {1000: [True, False, True, True], 2000: [True, True, True, True]}
    log = tmp_path / "train.log"
    handler = logging.FileHandler(log)
    logger = logging.getLogger("test_paired_outcomes")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    step_line = "step:1K smpl:64K ep:500 epch:4.2 loss:0.031 grdn:0.5 lr:1.0e-04 updt_s:0.300 data_s:0.040"
    for step, flags in outcomes.items():
        logger.info(step_line)
        logger.info(f"Eval policy at step {step}")
        metrics = lerobot_eval.TaskMetrics(sum_rewards=[float(f) for f in flags], max_rewards=[float(f) for f in flags],
                                           successes=flags, video_paths=[], predicted_video_paths=[])
        info = {"per_task": [{"task_group": "robosuite_precise", "task_id": 0, "metrics": metrics}],
                "overall": {"avg_sum_reward": 0.5, "pc_success": 100.0 * sum(flags) / len(flags), "n_episodes": 4}}
        for suite, suite_info in info.items():
            logger.info("Suite %s aggregated: %s", suite, suite_info)
    logger.removeHandler(handler)
    handler.close()
    parsed = pl.parse_log(log)
    assert parsed["curve"] == {1000: 75.0, 2000: 100.0}
    assert parsed["episodes"] == outcomes
    assert parsed["update_s_per_step"] == 0.3 and parsed["data_s_per_step"] == 0.04

    test = pl.paired_sign_test([True] * 6 + [True] * 44, [False] * 6 + [True] * 44)
    assert test == {"scenes": 50, "x_only": 6, "y_only": 0, "p_two_sided": 0.0312}
    assert pl.paired_sign_test([1, 0, 0, 0, 0], [0, 1, 1, 1, 1])["p_two_sided"] == 0.375  # 1 against 4
    assert pl.paired_sign_test([True, False], [True, False])["p_two_sided"] == 1.0  # no scene differs
    assert pl.paired_sign_test([True] * 40, [False] * 40)["p_two_sided"] == 1.82e-12  # 2 / 2^40, not rounded to 0
    with pytest.raises(ValueError, match="same scenes: 2 against 3"):
        pl.paired_sign_test([True, True], [True, True, False])


def test_paired_difference_interval_covers_the_true_difference():
    """intervals.paired_difference: the 95% interval of a success-rate difference on shared
    scenes holds the true difference in 95% of simulated evaluations (measured 0.951-0.964 over
    these four joint distributions, 2,000 evaluations each), at the sizes the benchmarks use."""
    _load(BENCHMARKS / "policy_lowdim.py")
    pl = sys.modules["bench_policy_lowdim"]
    rng = np.random.default_rng(0)
    # probabilities of (both succeed, x only, y only, neither) over the scenes
    for n, probs in [(50, (0.75, 0.10, 0.05, 0.10)), (400, (0.93, 0.04, 0.02, 0.01)),
                     (100, (0.85, 0.07, 0.01, 0.07)), (400, (0.90, 0.01, 0.06, 0.03))]:
        true, covered = probs[1] - probs[2], 0
        for _ in range(2000):
            cells = rng.choice(4, size=n, p=probs)
            low, high = pl.paired_difference(list(cells <= 1), list((cells == 0) | (cells == 2)))["ci95"]
            covered += low <= true <= high
        assert 0.935 <= covered / 2000 <= 0.975, (n, probs, covered)
    # the lift held-out block's default rule against TD: 397 and 398 of 400, 2 won and 3 lost
    x = [True] * 395 + [True, True] + [False] * 3
    y = [True] * 395 + [False, False] + [True] * 3
    assert pl.paired_difference(x, y) == {"difference": -0.0025, "ci95": (-0.0173, 0.0115)}
    assert pl.paired_difference(y, x) == {"difference": 0.0025, "ci95": (-0.0115, 0.0173)}  # swapped: mirrored
    assert pl.paired_difference([True] * 50, [True] * 50)["ci95"] == (-0.0714, 0.0714)
    with pytest.raises(ValueError, match="same scenes: 2 against 3"):
        pl.paired_difference([True, True], [True, True, False])


def test_scene_figure_shows_each_sets_outcome_per_scene(tmp_path):
    """policy_lowdim's scenes.png: one row per set, one cell per scene, green a success and red a
    failure, the held-out block beside the final evaluation's."""
    import matplotlib.image

    _load(BENCHMARKS / "policy_lowdim.py")
    pl = sys.modules["bench_policy_lowdim"]
    results = {"all": {"success_by_scene": "1" * 10, "heldout": [{"success_by_scene": "1" * 20, "seeds": [1010, 1029]}]},
               "none": {"success_by_scene": "0" * 10, "heldout": []}}
    path = tmp_path / "scenes.png"
    pl.plot_scenes(results, path)
    rgb = matplotlib.image.imread(path)[..., :3]
    green = (rgb[..., 1] > 0.5) & (rgb[..., 0] < 0.3)
    red = (rgb[..., 0] > 0.7) & (rgb[..., 1] < 0.3)
    grey = (abs(rgb[..., 0] - 0.85) < 0.03) & (abs(rgb[..., 1] - 0.85) < 0.03)
    # the success row fills both blocks, the failure row the first; its missing held-out run is grey
    assert green.sum() > 2 * red.sum() > 0 and grey.sum() > 0.5 * red.sum()
    rows_green, rows_red = green.any(axis=1).nonzero()[0], red.any(axis=1).nonzero()[0]
    assert rows_green.max() < rows_red.min()  # 'all' is drawn above 'none'


def test_policy_benchmarks_know_every_paper_task_by_the_registrys_names():
    """policy_lowdim reads each task's scale from the task's own module (no table of its own), and
    every task of the paper's table has one, under the registry's names and aliases."""
    from lerobot_precise_labels.sim.tasks import available_tasks, get_task

    _load(BENCHMARKS / "policy_lowdim.py")
    pl = sys.modules["bench_policy_lowdim"]
    for name in ("square_d0", "stack_d0", "coffee_d1", "coffee", "threading_d0", "three_piece_assembly_d0", "lift"):
        assert pl.canonical_task(name) == get_task(name).task_id and pl.canonical_task(name) in pl.TASK_DEFAULTS
    for task in available_tasks():
        policy = get_task(task).policy
        assert (task in pl.TASK_DEFAULTS) == (policy is not None), task
        if policy is not None:
            assert pl.TASK_DEFAULTS[task]["demos"] == policy.demos and pl.TASK_DEFAULTS[task]["steps"] == policy.steps
