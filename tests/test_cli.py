"""Every subcommand's `--help` works (argparse formats option help with %: a stray percent sign
in a config field's comment broke `label --help`)."""

from __future__ import annotations

import pytest

from lerobot_precise_labels.cli import SUBCOMMANDS, main


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_help(name, capsys):
    with pytest.raises(SystemExit) as e:
        main([name, "--help"])
    assert e.value.code in (0, None)
    out = capsys.readouterr().out
    assert "usage:" in out and "--" in out


def test_label_help_lists_the_real_rig_options(capsys):
    """`label --help` shows what a real rig's user sets, each with its help text, on one screen or
    two; `--help_all` every tuning option. The simulated sensor model is simulation's (benchmarks
    and tests pass it to `label_dataset` in Python), in neither."""
    from lerobot_precise_labels.cli import LABEL_ESSENTIALS

    with pytest.raises(SystemExit) as e:
        main(["label", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert len(out.splitlines()) < 100 and "label --help_all" in out
    for flag in LABEL_ESSENTIALS:
        assert f"\n  {flag} " in out, flag
    assert "--labeller.tracker.icp.max_iterations" not in out
    # every essential option says what it does (its help text), beyond draccus's type and default
    blocks = dict(__import__("lerobot_precise_labels.help_text", fromlist=["x"]).option_blocks(out))
    for flag in LABEL_ESSENTIALS:
        text = " ".join(blocks[flag]).split(flag, 1)[1]
        assert len(text.replace("(default:", "").split()) > 3, (flag, text)
    more = int(out.split(" more options")[0].split()[-1])
    with pytest.raises(SystemExit):
        main(["label", "--help_all"])
    full = capsys.readouterr().out
    assert "--labeller.tracker.icp.max_iterations" in full and more >= 100
    for flag in ("--labeller.rig.", "sensor_model", "calibration_error"):
        assert flag not in out and flag not in full, flag


def test_commands_keep_the_console_quiet(lift_td_hd, tmp_path):
    """One progress bar counting frames, and none of robosuite's, datatrove's or FFmpeg's lines,
    unless --verbose=true."""
    import subprocess
    import sys

    src = lift_td_hd["hd"].parent / "lift_iiwa.hdf5"  # 3 episodes x 30 frames

    def convert(out, *extra):
        cmd = [sys.executable, "-m", "lerobot_precise_labels.cli", "convert", f"--input={src}", f"--output_root={out}",
               "--repo_id=local/quiet", "--workers=2", *extra]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=900)

    quiet = convert(tmp_path / "quiet")
    assert quiet.returncode == 0, quiet.stderr[-2000:]
    console = quiet.stdout + quiet.stderr
    for chatter in ("robosuite WARNING", "SyntaxWarning", "[libx264", "x265 [info]", "encoded ", "[mp4 @",
                    "Launching pipeline", "PIPELINE"):
        assert chatter not in console, (chatter, console[-3000:])
    assert "90/90" in quiet.stderr and "frame" in quiet.stderr, quiet.stderr[-2000:]
    loud = convert(tmp_path / "loud", "--verbose=true")
    assert loud.returncode == 0, loud.stderr[-2000:]
    assert "Launching pipeline" in loud.stderr and "robosuite WARNING" in loud.stderr and "x265 [info]" in loud.stderr


def test_every_command_reads_a_config_file(tmp_path):
    """`--config_path=file.yaml` (draccus, as LeRobot's commands): a command's whole config from
    a file, flags overriding it."""
    from dataclasses import fields

    import draccus

    for name, command in SUBCOMMANDS.items():
        cls = command.config_class()
        try:
            default = cls()
        except (ValueError, TypeError, FileNotFoundError):  # defaults that need a flag (e.g. an input file)
            continue
        path = tmp_path / f"{name}.yaml"
        with open(path, "w") as f:
            draccus.dump(default, f)
        loaded = draccus.parse(config_class=cls, config_path=path, args=[])
        assert loaded == default, name
    label_cls = SUBCOMMANDS["label"].config_class()
    path = tmp_path / "label.yaml"
    path.write_text("workers: 3\nlabeller:\n  opening_smoothing_frames: 7\n  action:\n    type: next_pose\n    frames: 2\n")
    cfg = draccus.parse(config_class=label_cls, config_path=path, args=["--workers=4"])
    assert cfg.workers == 4 and cfg.labeller.opening_smoothing_frames == 7 and cfg.labeller.action.frames == 2
    assert "workers" in {f.name for f in fields(label_cls)}


# what a `--help` must not import: LeRobot's dataset stack, torch, the simulator, Open3D and the
# compiled kernels (each costs seconds; the help answers at once: benchmarks/cli_startup.py)
HEAVY_MODULES = ("torch", "torchvision", "lerobot.datasets", "datasets", "robosuite", "mujoco", "open3d", "numba",
                 "scipy.spatial", "cv2")


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_help_imports_no_heavy_library(name):
    import subprocess
    import sys

    code = ("import sys\nfrom lerobot_precise_labels.cli import main\n"
            f"try:\n    main([{name!r}, '--help'])\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            f"print('LOADED', [m for m in {HEAVY_MODULES!r} if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage:" in proc.stdout
    loaded = proc.stdout.rsplit("LOADED", 1)[1].strip()
    assert loaded == "[]", f"`{name} --help` imports {loaded}"
