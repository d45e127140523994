"""`lerobot-precise-labels <subcommand> --key=value ...` (draccus configs, LeRobot-style flags)."""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import draccus


def _print_json(cfg: Any, result: Any) -> None:
    print(json.dumps(result))


def _print_generated(cfg: Any, summary: Any) -> None:
    print(summary.to_json())


def _json_or(module: str, formatter: str) -> Callable[[Any, Any], None]:
    """Print the result as JSON with ``--json=true``, else as ``module.formatter`` writes it."""

    def show(cfg: Any, result: Any) -> None:
        print(json.dumps(result) if cfg.json else getattr(importlib.import_module(module), formatter)(result))

    return show


def _fail_on_clash(cfg: Any, result: dict) -> None:
    print(json.dumps(result))
    if not result["unique"]:
        bad = [f"{r['task']}/{r['robot']}/seed {r['seed']}: {r['clashes']}" for r in result["results"] if r["clashes"]]
        sys.exit("tool colour is not unique:\n  " + "\n  ".join(bad))


@dataclass(frozen=True)
class Subcommand:
    """One subcommand: ``function(config)`` of ``module`` with the config parsed from the flags
    (draccus: flags, ``--config_path=file.yaml`` with flags overriding it, scoped ``--help``),
    its result shown by ``show``. The module is imported only when the subcommand runs, so the
    command list and ``--help`` stay fast."""

    module: str
    config: str
    function: str
    doc: str
    show: Callable[[Any, Any], None] = _print_json
    # the options ``--help`` shows (help_text.py); empty: draccus's full help. ``--help_all``
    # always prints the full one
    essentials: tuple[str, ...] = ()

    def config_class(self) -> type:
        return getattr(importlib.import_module(self.module), self.config)

    def __call__(self, argv: list[str]) -> None:
        if "--help_all" in argv:
            argv = ["--help"]
        elif self.essentials and ("--help" in argv or "-h" in argv):
            from lerobot_precise_labels import help_text

            name = next(n for n, c in SUBCOMMANDS.items() if c is self)
            print(help_text.short_help(name, help_text.full_help(self.config_class()), self.essentials, self.doc))
            raise SystemExit(0)  # as draccus's --help does
        cfg = draccus.parse(config_class=self.config_class(), args=argv)  # --help prints and exits here
        _quiet_libraries()  # imports LeRobot's dataset stack: only for a run, never for --help
        self.show(cfg, getattr(importlib.import_module(self.module), self.function)(cfg))


_SIM, _LAB = "lerobot_precise_labels.sim", "lerobot_precise_labels.labelling"
# what labelling a recording sets (docs/labelling.md); the tuning options stay behind --help_all
LABEL_ESSENTIALS = (
    "--input_root", "--output_root", "--repo_id", "--workers", "--resume", "--push_to_hub", "--private",
    "--labeller.tool_rgba", "--labeller.hue_tolerance_deg", "--labeller.action.type",
    "--labeller.self_calibration.enabled", "--labeller.self_calibration.anchor_root",
    "--labeller.self_calibration.anchor_robot", "--poses_from", "--check_robot", "--oracle", "--scale.type",
)
SUBCOMMANDS: dict[str, Subcommand] = {
    "generate": Subcommand(f"{_SIM}.generate", "GenerateConfig", "generate",
                           "scripted demonstrations of a task on iiwa or panda -> robomimic HDF5", _print_generated),
    "convert": Subcommand("lerobot_precise_labels.conversion.convert", "ConvertConfig", "convert",
                          "replay a demonstration file in the rig -> LeRobot v3 dataset with calibrated RGB-D"),
    "calibrate": Subcommand(f"{_LAB}.rig_calibration", "CalibrateConfig", "calibrate",
                            "attach a rig calibration (OpenCV / ROS camera_info / JSON) to a recorded dataset's cameras"),
    "label": Subcommand(f"{_LAB}.transform", "LabelConfig", "label_dataset",
                        "estimate tool pose + opening from RGB-D for every frame -> new labelled dataset",
                        essentials=LABEL_ESSENTIALS),
    "fit-action-model": Subcommand(f"{_LAB}.action_model", "FitActionModelConfig", "fit_action_model",
                                   "fit the `fitted` action rule on a TD dataset (realised poses -> commanded setpoints)"),
    "eval-labels": Subcommand(f"{_LAB}.evaluate", "EvalLabelsConfig", "eval_labels",
                              "label errors vs ground truth (median/p95/max), gripper agreement, plots",
                              _json_or(f"{_LAB}.evaluate", "format_report")),
    "mix": Subcommand("lerobot_precise_labels.mixing.mix", "MixConfig", "mix",
                      "pick TD + HD episodes (seeded) -> one training dataset with only what the policy reads"),
    "push": Subcommand("lerobot_precise_labels.hub", "PushConfig", "push_dataset",
                       "push a labelled or mixed dataset to the Hugging Face Hub (LeRobot push_to_hub + card)"),
    "check-robot": Subcommand(f"{_SIM}.robot_check", "CheckRobotConfig", "check_robot",
                              "can this robot follow each labelled frame? IK margins -> label.robot_* columns + verdicts"),
    "check-colour": Subcommand(f"{_SIM}.colour_check", "ColourCheckConfig", "run_colour_check",
                               "fail if any non-gripper pixel in any task falls in the tool's colour range",
                               _fail_on_clash),
    "report": Subcommand("lerobot_precise_labels.training.report", "ReportConfig", "build_report",
                         "success rates of training runs -> the paper's table (best, best-10 mean) + curves PNG",
                         _json_or("lerobot_precise_labels.training.report", "format_markdown")),
    "summarise": Subcommand(f"{_SIM}.summary", "SummariseConfig", "summarise",
                            "what a generated file holds (JSON), optionally a PNG of every rig camera"),
}


def parsing_error_message(error: BaseException) -> str:
    """What a user should read of a draccus error: for a value that does not decode, the decoding
    error, which names the flag ("`episodes`: Couldn't parse 'x' into an int"); for a config's own
    validation error, which draccus wraps ("Couldn't instantiate ..."), the original error."""
    chain = [error]
    while chain[-1].__cause__ is not None:
        chain.append(chain[-1].__cause__)
    decoding = [e for e in chain if isinstance(e, draccus.utils.DecodingError)]
    return str(decoding[-1] if decoding else chain[-1])


def _take_verbose(name: str, args: list[str]) -> list[str]:
    """Remove ``--verbose[=true|false]`` from ``args``; when true, the libraries' console logging
    that compat/ filters out stays on, in this process and in its workers (environment)."""
    import os

    from lerobot_precise_labels.compat import VERBOSE_ENV

    rest, flag = [], None
    for a in args:
        if a == "--verbose" or a.startswith("--verbose="):
            value = a.partition("=")[2].lower() or "true"
            if value not in ("true", "false", "1", "0"):
                sys.exit(f"lerobot-precise-labels {name}: error: --verbose takes true or false, got {value!r}")
            flag = value in ("true", "1")
        else:
            rest.append(a)
    if flag is not None:
        os.environ[VERBOSE_ENV] = "1" if flag else "0"
    return rest


def _quiet_libraries() -> None:
    """FFmpeg's and LeRobot's console output off unless ``--verbose=true`` (compat/)."""
    from lerobot_precise_labels.compat import ffmpeg_quiet, lerobot_bars_quiet

    ffmpeg_quiet.install()
    lerobot_bars_quiet.install()


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: lerobot-precise-labels <subcommand> [--key=value ...]\n\nsubcommands:")
        for name, command in SUBCOMMANDS.items():
            print(f"  {name:17s} {command.doc}")
        print("\n`lerobot-precise-labels <subcommand> --help` lists a subcommand's options.")
        print("`--verbose=true` (any subcommand) shows robosuite, datatrove and FFmpeg logging (off by default).")
        return
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        sys.exit(f"unknown subcommand {name!r}; choose one of: {', '.join(SUBCOMMANDS)}")
    rest = _take_verbose(name, rest)
    try:
        SUBCOMMANDS[name](rest)
    except draccus.utils.ParsingError as e:
        sys.exit(f"lerobot-precise-labels {name}: error: {parsing_error_message(e)}")
    except KeyError as e:  # its str() quotes the message
        sys.exit(f"lerobot-precise-labels {name}: error: {e.args[0] if e.args else e}")
    except (FileExistsError, ValueError, RuntimeError, OSError) as e:
        sys.exit(f"lerobot-precise-labels {name}: error: {e}")


if __name__ == "__main__":
    main()
