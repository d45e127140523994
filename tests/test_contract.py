"""The dataset contract is a leaf: labelling, mixing and the Hub code load without the simulator."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

LEAF_PACKAGES = ["lerobot_precise_labels", "lerobot_precise_labels.contract", "lerobot_precise_labels.cli",
                 "lerobot_precise_labels.labelling", "lerobot_precise_labels.labelling.transform",
                 "lerobot_precise_labels.labelling.rig_correction", "lerobot_precise_labels.labelling.run_summary",
                 "lerobot_precise_labels.labelling.poses_from", "lerobot_precise_labels.labelling.dataset_io",
                 "lerobot_precise_labels.labelling.evaluate", "lerobot_precise_labels.labelling.rig_calibration",
                 "lerobot_precise_labels.labelling.tracker", "lerobot_precise_labels.labelling.video_frames",
                 "lerobot_precise_labels.mixing", "lerobot_precise_labels.mixing.mix", "lerobot_precise_labels.hub",
                 "lerobot_precise_labels.io.robomimic_hdf5"]


@pytest.mark.parametrize("module", LEAF_PACKAGES)
def test_labelling_and_mixing_import_without_the_simulator(module):
    code = (f"import sys, json, {module}; "
            "print(json.dumps([m for m in ('robosuite', 'mujoco') if m in sys.modules]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == [], f"{module} imports the simulator"


def test_contract_keys_are_lerobots():
    from lerobot.utils import constants

    from lerobot_precise_labels import contract

    assert contract.STATE_KEY == constants.OBS_STATE
    assert contract.ACTION_KEY == constants.ACTION
    assert contract.ENVIRONMENT_STATE_KEY == constants.OBS_ENV_STATE
    assert contract.rgb_key("agentview") == f"{constants.OBS_IMAGES}.agentview"
    assert contract.STATE_DIM == contract.ACTION_DIM == 10


def test_sidecar_reader(tmp_path):
    from lerobot_precise_labels.contract import SIDECAR, Sidecar, read_sidecar, write_sidecar

    assert read_sidecar(tmp_path) == Sidecar() and not read_sidecar(tmp_path).labelled
    (tmp_path / "meta").mkdir()
    scene = {"env_kwargs": {"tool_rgba": [1, 0, 1, 1]}}
    write_sidecar(tmp_path, Sidecar(role="hd", robot="iiwa", scene_env_args=scene))
    assert json.loads((tmp_path / SIDECAR).read_text()) == {"role": "hd", "robot": "iiwa", "labelled": False,
                                                            "scene_env_args": scene, "contract_version": 2}
    back = read_sidecar(tmp_path)
    assert (back.role, back.robot, back.recorded_tool_rgba) == ("hd", "iiwa", (1, 0, 1, 1))
    # keys a newer version wrote survive a read and a write
    (tmp_path / SIDECAR).write_text(json.dumps({"role": "td", "future_key": {"a": 1}}))
    back = read_sidecar(tmp_path)
    assert back.role == "td" and back.extra == {"future_key": {"a": 1}}
    write_sidecar(tmp_path, back)
    assert json.loads((tmp_path / SIDECAR).read_text())["future_key"] == {"a": 1}
    (tmp_path / SIDECAR).write_text("{not json")
    with pytest.raises(ValueError, match="precise_labels.json"):
        read_sidecar(tmp_path)


def test_a_sidecar_of_any_earlier_layout_reads_as_todays_and_a_newer_one_is_refused(tmp_path):
    """One upgrade path: a sidecar from before the version field (version 1), whose labeller record
    is flat, lacks the checks and smoothers and carries the old rig model, reads as today's record
    of the settings that made its labels, and builds the same labeller as today's record; a sidecar
    of a newer layout is refused with what to do."""
    from dataclasses import replace

    from lerobot_precise_labels.contract import (
        CONTRACT_VERSION,
        SIDECAR,
        read_sidecar,
        upgrade_labeller_record,
        upgrade_sidecar,
        write_sidecar,
    )
    from lerobot_precise_labels.labelling.episode import LabellerConfig
    from lerobot_precise_labels.labelling.identity import IdentityCheckConfig
    from lerobot_precise_labels.labelling.smoothing import PoseSmoothingConfig
    from lerobot_precise_labels.labelling.tracker import GlobalRegistration, TrackerConfig

    today = json.loads(json.dumps(LabellerConfig().to_record()))
    old = {k: v for k, v in today.items() if k not in ("points", "identity", "depth_agreement", "surface_agreement",
                                                        "opening_smoothing_frames", "pose_smoothing",
                                                        "gripper_noise_multiple", "gripper_event_travel_m",
                                                        "self_calibration")}
    old["tracker"] = {"icp_max_correspondence_m": 0.008, "icp_max_iterations": 30, "icp_max_points": 2000,
                      "opening_damping": 1e-3, "huber_m": 0.0005, "min_finger_points": 20,
                      "opening_truncation_m": 0.005, "min_tool_points": 60, "fitness_min": 0.9, "rmse_max_m": 0.003,
                      "grid_cell_m": 0.001, "global_voxel_m": 0.005, "ransac_iterations": 100000, "seed": 0}
    old["rig"] = {"depth_noise": "kinect"}
    old["action"] = {k: v for k, v in old["action"].items() if k != "gripper_release_lead_frames"}
    (tmp_path / "meta").mkdir()
    (tmp_path / SIDECAR).write_text(json.dumps({"role": "hd", "labelled": True, "labelling": {"labeller": old}}))
    back = read_sidecar(tmp_path)
    assert back.contract_version == CONTRACT_VERSION == 2 and back.extra == {}
    record = back.labelling["labeller"]
    assert record["identity"] == {"enabled": False} and record["pose_smoothing"] == {"window_frames": 1}
    assert record["self_calibration"] == {"enabled": False} and "rig" not in record
    assert record["tracker"]["global_registration"]["ransac_iterations"] == 100000
    assert record["action"]["gripper_release_lead_frames"] == old["action"].get("gripper_lead_frames", 2)
    built = LabellerConfig.from_record(record)
    assert built == LabellerConfig.from_record(old)  # the one path, whichever door it is entered by
    assert built.identity == IdentityCheckConfig(enabled=False) and built.pose_smoothing == PoseSmoothingConfig(1)
    assert built.tracker == TrackerConfig(global_registration=GlobalRegistration(ransac_iterations=100000))
    assert upgrade_labeller_record(record) == record and upgrade_sidecar(upgrade_sidecar({"labelling": {
        "labeller": old}})) == upgrade_sidecar({"labelling": {"labeller": old}})  # idempotent
    assert LabellerConfig.from_record(today) == LabellerConfig()  # today's record: unchanged
    write_sidecar(tmp_path, replace(back, role="td"))
    assert json.loads((tmp_path / SIDECAR).read_text())["contract_version"] == 2
    (tmp_path / SIDECAR).write_text(json.dumps({"role": "td", "contract_version": 3}))
    with pytest.raises(ValueError, match=r"precise_labels.json: written by a newer lerobot-precise-labels \(contract "
                                         r"version 3; this one reads 1 to 2\): upgrade the package"):
        read_sidecar(tmp_path)
    (tmp_path / SIDECAR).write_text(json.dumps({"contract_version": "2"}))
    with pytest.raises(ValueError, match="contract_version must be a positive integer"):
        read_sidecar(tmp_path)


def test_an_old_quaternion_object_state_is_refused_with_the_fix():
    from lerobot_precise_labels.contract import (
        ENVIRONMENT_STATE_KEY,
        DatasetLayoutError,
        check_environment_state,
        environment_state_names,
    )

    names = environment_state_names(("cubeA_main", "cubeB_main"))
    check_environment_state({ENVIRONMENT_STATE_KEY: {"shape": [18], "names": names}}, "ok")  # today's layout
    check_environment_state({}, "no object state")  # datasets for image policies carry none
    old = [f"{b}.{c}" for b in ("cubeA_main", "cubeB_main") for c in ("x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")]
    with pytest.raises(DatasetLayoutError, match=r"data/stack_td: .*7 values per object.*re-convert"):
        check_environment_state({ENVIRONMENT_STATE_KEY: {"shape": [14], "names": old}}, "data/stack_td")
    with pytest.raises(DatasetLayoutError, match=r"weird: .*shape \[10\].*9 values per object"):
        check_environment_state({ENVIRONMENT_STATE_KEY: {"shape": [10], "names": None}}, "weird")


def test_dataset_guide_names_the_camera_keys_the_converter_writes():
    """docs/dataset.md: the reconstruction keys carry the rig's own camera names (a --rig file's
    names as they are), and the built-in rig's names are the ones it lists."""
    from pathlib import Path

    from lerobot_precise_labels.sim.rig import RigConfig

    guide = (Path(__file__).resolve().parents[1] / "docs" / "dataset.md").read_text()
    assert "`observation.images.<camera>`" in guide and "`observation.depth.<camera>`" in guide
    assert "rig_<name>" not in guide
    for name in RigConfig().reconstruction_camera_names:
        assert f"`{name}`" in guide, name


# The package's rooms from the bottom up: a module imports only from its own room or a lower one.
# labelling sits below sim so that labelling a real recording never needs the simulator.
LAYERS = (
    {"__init__", "contract", "geometry", "camera_geometry", "checks", "tool_colour", "lazy", "compat", "io", "scale",
     "training"},
    {"labelling", "mixing", "hub"},
    {"sim"},
    {"conversion", "envs"},
    {"cli", "help_text"},
)
# lower -> higher imports allowed inside a function, each with its reason
LAZY_UPWARD = {("labelling.rules.ilc", "sim.free_space"),  # the ilc rule simulates the robot's arm
               ("labelling.transform", "sim.robot_check"),  # --check_robot: the robot's kinematics
               ("labelling.rig_correction", "sim.robot_check"),  # a joint-state anchor: the robot's kinematics
               ("labelling.run_summary", "sim.robot_check"),  # --check_robot's verdicts, said
               ("labelling.transform", "sim.task_facts")}  # --check_robot: the task whose scene places the robot


def test_no_room_imports_from_a_higher_one():
    import ast

    package = Path(__file__).resolve().parents[1] / "lerobot_precise_labels"
    rank = {room: i for i, rooms in enumerate(LAYERS) for room in rooms}
    found = set()
    for f in sorted(package.rglob("*.py")):
        rel = f.relative_to(package).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        module = ".".join(parts) or "__init__"
        room = parts[0] if parts else "__init__"
        found.add(room)
        for node in ast.walk(ast.parse(f.read_text())):
            if not (isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("lerobot_precise_labels.")):
                continue
            target = node.module.removeprefix("lerobot_precise_labels.")
            target_room = target.split(".")[0]
            assert room in rank and target_room in rank, f"{f}: room {room!r} or {target_room!r} has no layer"
            if rank[target_room] <= rank[room]:
                continue
            lazy = node.col_offset > 0
            assert lazy and (module, target) in LAZY_UPWARD, (
                f"{f.relative_to(package.parent)}:{node.lineno} imports {node.module} from a higher room "
                f"({room} -> {target_room})")
    assert found == set(rank), sorted(set(rank) ^ found)
