"""A subcommand's short ``--help``: the options a first run sets, cut from draccus's full help.

``label`` has some 150 options (every tracker, check and rule setting); a user labelling a
recording sets a handful. ``--help`` shows those with draccus's own text for each (so the two
never disagree) and says how many more there are; ``--help_all`` prints draccus's full help.
"""

from __future__ import annotations

import contextlib
import io
import re

import draccus

_OPTION = re.compile(r"^  (-h, )?(--[\w.]+)")


def full_help(config_class: type) -> str:
    """draccus's ``--help`` of ``config_class``, as text."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        draccus.parse(config_class=config_class, args=["--help"])
    return out.getvalue()


def option_blocks(text: str) -> list[tuple[str, list[str]]]:
    """(flag, its lines) of every option described after the usage, in order (a flag that
    draccus lists twice, as a config-file option and in its section, appears twice)."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line == "options:"), -1)  # -1: no usage block
    blocks: list[tuple[str, list[str]]] = []
    for line in lines[start + 1:]:
        m = _OPTION.match(line)
        if m:
            blocks.append((m.group(2), [line]))
        elif blocks and line.startswith("    ") and line.strip():
            blocks[-1][1].append(line)  # a continuation of the option's help
        else:
            blocks.append(("", []))  # a section title or a blank: ends the option before it
    # draccus also lists each nested config as an option taking a file ("Config file for ..."):
    # that is --config_path's job, not an option of its own
    return [(flag, body) for flag, body in blocks if flag and "Config file for" not in " ".join(body)]


def short_help(command: str, text: str, essentials: tuple[str, ...], description: str) -> str:
    """The usage, ``description`` and the ``essentials`` options' blocks of draccus's ``text``
    (each flag's last description: its section's, which carries the help and the default)."""
    blocks = {flag: body for flag, body in option_blocks(text)}
    missing = [f for f in essentials if f not in blocks]
    if missing:
        raise KeyError(f"{command}: short help names options the config does not have: {missing}")
    every = set(blocks) - {"--config_path", "--help"}
    shown = [line for flag in essentials for line in blocks[flag]]
    return "\n".join([
        f"usage: lerobot-precise-labels {command} [--key=value ...]", "", description, "",
        "the options a first run sets:", *shown, "",
        f"{len(every - set(essentials))} more options (the tracker, the checks, each action rule, cluster "
        f"scheduling): `lerobot-precise-labels {command} --help_all`. A YAML/JSON file of any of them: "
        "--config_path=FILE (flags override it).",
    ])
