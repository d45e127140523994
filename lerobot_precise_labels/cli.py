"""`lerobot-precise-labels <subcommand> --key=value ...` (draccus configs, LeRobot-style flags)."""

from __future__ import annotations

import sys
from collections.abc import Callable

import draccus


def _generate(argv: list[str]) -> None:
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    cfg = draccus.parse(config_class=GenerateConfig, args=argv)
    print(generate(cfg).to_json())


def _summarise(argv: list[str]) -> None:
    import json

    from lerobot_precise_labels.sim.summary import SummariseConfig, render_snapshot, summarise_file

    cfg = draccus.parse(config_class=SummariseConfig, args=argv)
    summary = summarise_file(cfg.input)
    if cfg.snapshot is not None:
        summary["snapshot"] = str(render_snapshot(cfg.input, cfg.snapshot, cfg.snapshot_frame))
    print(json.dumps(summary))


def _check_colour(argv: list[str]) -> None:
    import json

    from lerobot_precise_labels.sim.colour_check import ColourCheckConfig, run_colour_check

    result = run_colour_check(draccus.parse(config_class=ColourCheckConfig, args=argv))
    print(json.dumps(result))
    if not result["unique"]:
        bad = [f"{r['task']}/{r['robot']}/seed {r['seed']}: {r['clashes']}" for r in result["results"] if r["clashes"]]
        sys.exit("tool colour is not unique:\n  " + "\n  ".join(bad))


def _eval_labels(argv: list[str]) -> None:
    import json

    from lerobot_precise_labels.labelling.evaluate import EvalLabelsConfig, eval_labels, format_report

    cfg = draccus.parse(config_class=EvalLabelsConfig, args=argv)
    report = eval_labels(cfg)
    print(json.dumps(report) if cfg.json else format_report(report))


def _report(argv: list[str]) -> None:
    import json

    from lerobot_precise_labels.training.report import ReportConfig, build_report, format_markdown

    cfg = draccus.parse(config_class=ReportConfig, args=argv)
    report = build_report(cfg)
    print(json.dumps(report) if cfg.json else format_markdown(report))


def _json_command(module: str, config: str, function: str) -> Callable[[list[str]], None]:
    """A subcommand that parses ``config`` from the flags, calls ``function`` and prints its JSON.

    The module is imported only when the subcommand runs, so ``--help`` stays fast.
    """

    def run(argv: list[str]) -> None:
        import importlib
        import json

        mod = importlib.import_module(module)
        print(json.dumps(getattr(mod, function)(draccus.parse(config_class=getattr(mod, config), args=argv))))

    return run


# every subcommand's config (draccus: flags, `--config_path=file.yaml` with flags overriding it,
# and scoped `--help`)
CONFIG_CLASSES: dict[str, tuple[str, str]] = {
    "generate": ("lerobot_precise_labels.sim.generate", "GenerateConfig"),
    "convert": ("lerobot_precise_labels.conversion.convert", "ConvertConfig"),
    "calibrate": ("lerobot_precise_labels.labelling.rig_calibration", "CalibrateConfig"),
    "label": ("lerobot_precise_labels.labelling.transform", "LabelConfig"),
    "fit-action-model": ("lerobot_precise_labels.labelling.action_model", "FitActionModelConfig"),
    "eval-labels": ("lerobot_precise_labels.labelling.evaluate", "EvalLabelsConfig"),
    "mix": ("lerobot_precise_labels.mixing.mix", "MixConfig"),
    "push": ("lerobot_precise_labels.hub", "PushConfig"),
    "check-colour": ("lerobot_precise_labels.sim.colour_check", "ColourCheckConfig"),
    "report": ("lerobot_precise_labels.training.report", "ReportConfig"),
    "summarise": ("lerobot_precise_labels.sim.summary", "SummariseConfig"),
}

SUBCOMMANDS: dict[str, tuple[Callable[[list[str]], None], str]] = {
    "generate": (_generate, "scripted demonstrations of a task on iiwa or panda -> robomimic HDF5"),
    "convert": (_json_command("lerobot_precise_labels.conversion.convert", "ConvertConfig", "convert"), "replay a demonstration file in the rig -> LeRobot v3 dataset with calibrated RGB-D"),
    "calibrate": (_json_command("lerobot_precise_labels.labelling.rig_calibration", "CalibrateConfig", "calibrate"), "attach a rig calibration (OpenCV / ROS camera_info / JSON) to a recorded dataset's cameras"),
    "label": (_json_command("lerobot_precise_labels.labelling.transform", "LabelConfig", "label_dataset"), "estimate tool pose + opening from RGB-D for every frame -> new labelled dataset"),
    "fit-action-model": (_json_command("lerobot_precise_labels.labelling.action_model", "FitActionModelConfig", "fit_action_model"), "fit the `fitted` action rule on a TD dataset (realised poses -> commanded setpoints)"),
    "eval-labels": (_eval_labels, "label errors vs ground truth (median/p95/max), gripper agreement, plots"),
    "mix": (_json_command("lerobot_precise_labels.mixing.mix", "MixConfig", "mix"), "pick TD + HD episodes (seeded) -> one training dataset with only what the policy reads"),
    "push": (_json_command("lerobot_precise_labels.hub", "PushConfig", "push_dataset"), "push a labelled or mixed dataset to the Hugging Face Hub (LeRobot push_to_hub + card)"),
    "check-colour": (_check_colour, "fail if any non-gripper pixel in any task falls in the tool's colour range"),
    "report": (_report, "success rates of training runs -> the paper's table (best, best-10 mean) + curves PNG"),
    "summarise": (_summarise, "what a generated file holds (JSON), optionally a PNG of every rig camera"),
}


def _take_verbose(name: str, args: list[str]) -> list[str]:
    """Remove ``--verbose[=true|false]`` from ``args``; when true, the libraries' console logging
    that compat/ filters out stays on, in this process and in its workers (environment)."""
    import os

    from lerobot_precise_labels.compat import VERBOSE_ENV, ffmpeg_quiet, lerobot_bars_quiet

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
    ffmpeg_quiet.install()
    lerobot_bars_quiet.install()
    return rest


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: lerobot-precise-labels <subcommand> [--key=value ...]\n\nsubcommands:")
        for name, (_, doc) in SUBCOMMANDS.items():
            print(f"  {name:12s} {doc}")
        print("\n`lerobot-precise-labels <subcommand> --help` lists a subcommand's options.")
        print("`--verbose=true` (any subcommand) shows robosuite, datatrove and FFmpeg logging (off by default).")
        return
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        sys.exit(f"unknown subcommand {name!r}; choose one of: {', '.join(SUBCOMMANDS)}")
    rest = _take_verbose(name, rest)
    try:
        SUBCOMMANDS[name][0](rest)
    except draccus.utils.ParsingError as e:
        # draccus wraps a config's own validation error ("Couldn't instantiate ..."): show the cause
        root = e
        while root.__cause__ is not None:
            root = root.__cause__
        sys.exit(f"lerobot-precise-labels {name}: error: {root}")
    except (FileExistsError, ValueError, KeyError, RuntimeError, OSError) as e:
        sys.exit(f"lerobot-precise-labels {name}: error: {e}")


if __name__ == "__main__":
    main()
