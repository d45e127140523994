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
    with pytest.raises(SystemExit):
        main(["label", "--help"])
    out = capsys.readouterr().out
    for flag in ("--labeller.rig.sensor", "--labeller.self_calibration.enabled", "--labeller.action.type"):
        assert flag in out
