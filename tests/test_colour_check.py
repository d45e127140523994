"""The tool colour must be unique in every scene; a clashing colour must be caught."""

import pytest
from conftest import ROBOTS, TASKS, scene

from lerobot_precise_labels.sim.colour_check import ToolColourClash, check_tool_colour_unique, colour_report
from lerobot_precise_labels.sim.factory import make_env
from lerobot_precise_labels.tool_colour import HsvColourRange


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_default_tool_colour_is_unique(task, robot):
    reports = check_tool_colour_unique(scene(task, robot))
    by_cam = {r.camera: r for r in reports}
    # the check is only meaningful if the tool is actually seen, and seen in its own colour
    for cam in scene(task, robot).rig.reconstruction_camera_names:
        assert by_cam[cam].tool_pixels > 100, cam
        assert by_cam[cam].tool_pixels_in_range > 0.9 * by_cam[cam].tool_pixels, cam


def test_clashing_tool_colour_fails_clearly():
    # Lift's cube is red: a red tool must be refused, naming the camera and the cube geom.
    env = make_env("lift", "iiwa", tool_rgba=(1.0, 0.0, 0.0, 1.0))
    env.reset()
    with pytest.raises(ToolColourClash, match=r"camera rig_\w+: \d+ non-gripper pixels.*cube"):
        check_tool_colour_unique(env)
    reports = colour_report(env, HsvColourRange.around_rgba((1.0, 0.0, 0.0, 1.0)))
    assert sum(r.clashing_pixels for r in reports) > 50
    env.close()


def test_cli_check_colour_exit_code_follows_the_verdict():
    import json
    import subprocess
    import sys

    base = [sys.executable, "-m", "lerobot_precise_labels.cli", "check-colour", "--tasks=[lift]", "--robots=[iiwa]",
            "--seeds=[0]"]
    ok = subprocess.run(base, capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr[-1500:]
    assert json.loads(ok.stdout.strip().splitlines()[-1])["unique"] is True
    bad = subprocess.run([*base, "--tool_rgba=[1,0,0,1]"], capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "lift/iiwa/seed 0" in bad.stderr and "cube" in bad.stderr
