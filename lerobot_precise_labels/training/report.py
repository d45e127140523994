"""`lerobot-precise-labels report`: success rates of training runs -> the paper's table + curves.

Per run it reports the best single evaluation (max success %), the mean of the best
``window`` (10) *consecutive* evaluations -- a sliding window over the evaluations ordered by
training step, which rewards a policy that is good for a stretch of training rather than one
lucky checkpoint -- and the epoch (and step) where that window starts. Rows are the mixes
(``<task>_<n>td_<m>hd``, shown as "50 TD + 200 HD"), printed as a markdown table or as JSON,
plus one PNG of success rate against epoch with one line per mix (one panel per task).

Where the numbers come from (LeRobot 0.6.1, read from its source):

* ``lerobot-train`` evaluates every ``env_eval_freq`` steps but writes **no metrics file**: the
  result goes to the console log (``Eval policy at step N`` then
  ``Suite overall aggregated: {..., 'pc_success': X, 'n_episodes': E, ...}``) and to wandb; on
  disk there are only videos (``<output_dir>/eval/videos_step_<N>/``). So the recipes tee the
  console into ``outputs/train/<run>.log`` and this report parses that log (``<run>.log`` next
  to the run directory, ``<run>/train.log``, or ``--logs``).
* ``lerobot-eval`` writes ``<output_dir>/eval_info.json``:
  ``{"per_task": [...], "per_group": {...}, "overall": {"pc_success": %, "n_episodes": E, ...}}``
  (``overall``, not ``aggregated``: ``aggregated`` is the older single-env layout, also read).
  Evaluating each checkpoint afterwards::

      lerobot-eval --policy.path=<run>/checkpoints/<step>/pretrained_model \\
          --env.type=robosuite_precise \\
          --env.task=<task> --env.robot=panda --eval.n_episodes=50 --eval.batch_size=10 \\
          --policy.device=cuda --output_dir=<run>/eval/<step>

  gives ``<run>/eval/<step>/eval_info.json``; the step is the last all-digit directory between
  the run directory and the file, so a bare folder of ``<step>/eval_info.json`` works too.
* Checkpoints are ``<output_dir>/checkpoints/<step, zero-padded to 6>/pretrained_model/`` with
  ``train_config.json`` (plus a ``checkpoints/last`` symlink); its ``dataset`` names the mix and
  ``batch_size`` converts steps to epochs.

Epochs are LeRobot's own: ``epoch = step * batch_size / num_frames`` (what its training log
prints as ``epch``). ``num_frames`` comes from the log (``dataset.num_frames=``) or the mix's
``meta/info.json``; without it the report falls back to steps and says so.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lerobot_precise_labels.checks import require_at_least

EVAL_INFO = "eval_info.json"
TRAIN_CONFIG = "train_config.json"
MIX_RE = re.compile(r"^(?P<task>.+)_(?P<td>\d+)td_(?P<hd>\d+)hd$")
# the paper's column order of mixes (td, hd); others follow in the order given
PAPER_MIX_ORDER = ((50, 0), (200, 0), (0, 200), (50, 50), (50, 100), (50, 200), (50, 400))

_EVAL_START = re.compile(r"Eval policy at step (\d+)")
_OVERALL = re.compile(r"Suite overall aggregated: (\{.*\})")
_NUM_FRAMES = re.compile(r"dataset\.num_frames=(\d+)")
_BATCH = re.compile(r"\{'batch_size': (\d+),")  # first line of the pformat'ed TrainPipelineConfig
_OUTPUT_DIR = re.compile(r"Output dir: (\S+)")
_PC = re.compile(r"'pc_success': ([-+0-9.eE]+|nan|inf)")
_NEP = re.compile(r"'n_episodes': (\d+)")


@dataclass
class ReportConfig:
    """Collect success rates of training runs into the paper's table.

    ``runs``: run directories (a ``lerobot-train`` output_dir, or a folder of ``lerobot-eval``
    outputs ``<step>/eval_info.json``) or training logs (``*.log``), e.g.
    ``--runs='[outputs/train/square_d0_50td_0hd,outputs/train/square_d0_50td_200hd]'``.
    """

    runs: list[Path] = field(default_factory=list)
    # one training log per run, in the order of --runs (default: <run>.log or <run>/train.log)
    logs: list[Path] | None = None
    # row names, in the order of --runs (default: the mix name from the train config / directory)
    names: list[str] | None = None
    # where evaluations come from: "auto" (eval_info.json files if any, else the training log),
    # "eval_info" or "log"
    source: str = "auto"
    window: int = 10  # consecutive evaluations averaged ("best 10")
    json: bool = False  # print JSON instead of the markdown table
    plot: Path | None = Path("outputs/report/training_curves.png")  # PNG of the curves; null: none
    # the curves' x axis: "epoch" (the paper's) or "step" (runs trained for the same steps on
    # datasets of different sizes, e.g. 10 TD against 10 TD + 50 HD)
    plot_x: str = "epoch"

    def __post_init__(self):
        self.runs = [Path(r) for r in self.runs]
        if not self.runs:
            raise ValueError("--runs is empty: give one or more run directories or training logs")
        if self.source not in ("auto", "eval_info", "log"):
            raise ValueError(f"--source must be auto, eval_info or log, got {self.source!r}")
        if self.plot_x not in ("epoch", "step"):
            raise ValueError(f"--plot_x must be epoch or step, got {self.plot_x!r}")
        require_at_least("--window", self.window, 1)
        for opt in ("logs", "names"):
            v = getattr(self, opt)
            if v is not None and len(v) != len(self.runs):
                raise ValueError(f"--{opt} has {len(v)} entries for {len(self.runs)} runs")
        if self.logs is not None:
            self.logs = [Path(p) for p in self.logs]


@dataclass
class Evaluation:
    step: int
    pc_success: float  # percent, 0..100
    n_episodes: int | None
    source: str  # file it came from
    epoch: float | None = None


@dataclass
class RunSummary:
    name: str  # mix name (e.g. square_d0_50td_200hd) or what --names gave
    task: str | None
    mix: str  # "50 TD + 200 HD" when the name is a mix name, else the name
    run: str
    source: str  # "eval_info" or "log"
    n_evals: int
    episodes_per_eval: list[int]  # distinct n_episodes seen (50 for the paper's setup)
    best: float
    best_step: int
    best_epoch: float | None
    window: int  # evaluations actually averaged (< requested when the run has fewer)
    window_mean: float
    window_start_step: int
    window_start_epoch: float | None
    note: str | None  # e.g. "only 6 evaluations: window = all 6"
    num_frames: int | None
    batch_size: int | None
    curve: list[dict] = field(default_factory=list)  # [{"step", "epoch", "pc_success"}] by step


# --- reading ----------------------------------------------------------------------------------
def read_eval_info(path: Path) -> tuple[float, int | None]:
    """(pc_success %, n_episodes) of one ``eval_info.json`` (lerobot 0.6.1 ``overall``, or older ``aggregated``)."""
    info = json.loads(Path(path).read_text())
    for key in ("overall", "aggregated"):
        if isinstance(info.get(key), dict) and "pc_success" in info[key]:
            agg = info[key]
            n = agg.get("n_episodes")
            if n is None and isinstance(info.get("per_episode"), list):
                n = len(info["per_episode"])
            return float(agg["pc_success"]), (int(n) if n is not None else None)
    raise ValueError(f"{path}: no overall.pc_success (lerobot-eval >= 0.4) or aggregated.pc_success in it")


def _step_of(rel: Path) -> int | None:
    digits = [p for p in rel.parent.parts if p.isdigit()]
    return int(digits[-1]) if digits else None


def find_eval_infos(run_dir: Path) -> list[Evaluation]:
    """Every ``eval_info.json`` under ``run_dir`` (symlinks such as ``checkpoints/last`` not followed)."""
    evals: dict[int, Evaluation] = {}
    for dirpath, _dirs, files in os.walk(run_dir):
        if EVAL_INFO not in files:
            continue
        path = Path(dirpath) / EVAL_INFO
        step = _step_of(path.relative_to(run_dir))
        if step is None:
            raise ValueError(f"{path}: cannot tell the training step (expected a <step>/ directory, "
                             f"e.g. {run_dir}/eval/005000/{EVAL_INFO})")
        if step in evals:
            raise ValueError(f"two evaluations of step {step}: {evals[step].source} and {path}")
        pc, n = read_eval_info(path)
        evals[step] = Evaluation(step, pc, n, str(path))
    return [evals[s] for s in sorted(evals)]


@dataclass
class TrainLog:
    evaluations: list[Evaluation]
    num_frames: int | None
    batch_size: int | None
    output_dir: Path | None


def parse_train_log(path: Path) -> TrainLog:
    """Training-time evaluations from a ``lerobot-train`` console log (see the module docstring).

    tqdm's carriage returns put several messages on one physical line, so matches are searched
    anywhere in the text, in order; a step evaluated twice (a resumed run) keeps its last result.
    """
    text = Path(path).read_text(errors="replace")
    events = [(m.start(), "step", m) for m in _EVAL_START.finditer(text)]
    events += [(m.start(), "overall", m) for m in _OVERALL.finditer(text)]
    evals: dict[int, Evaluation] = {}
    step = None
    for _, kind, m in sorted(events, key=lambda e: e[0]):
        if kind == "step":
            step = int(m.group(1))
            continue
        if step is None:
            continue
        blob = m.group(1)
        pc = _PC.search(blob)
        if pc is None:
            continue
        n = _NEP.search(blob)
        evals[step] = Evaluation(step, float(pc.group(1)), int(n.group(1)) if n else None, str(path))
        step = None
    nf, bs, od = _NUM_FRAMES.search(text), _BATCH.search(text), _OUTPUT_DIR.search(text)
    return TrainLog([evals[s] for s in sorted(evals)], int(nf.group(1)) if nf else None,
                    int(bs.group(1)) if bs else None, Path(od.group(1)) if od else None)


def read_train_config(run_dir: Path) -> dict | None:
    """``train_config.json`` of the run's latest checkpoint (``checkpoints/<step>/pretrained_model/``)."""
    ckpts = Path(run_dir) / "checkpoints"
    if not ckpts.is_dir():
        return None
    steps = sorted((int(p.name), p) for p in ckpts.iterdir() if p.name.isdigit() and p.is_dir())
    for _, p in reversed(steps):
        f = p / "pretrained_model" / TRAIN_CONFIG
        if f.exists():
            return json.loads(f.read_text())
    return None


def _dataset_frames(cfg: dict | None) -> int | None:
    root = ((cfg or {}).get("dataset") or {}).get("root")
    info = Path(root) / "meta" / "info.json" if root else None
    if info is not None and info.exists():
        return int(json.loads(info.read_text())["total_frames"])
    return None


def _mix_name(cfg: dict | None, fallback: str) -> str:
    ds = (cfg or {}).get("dataset") or {}
    for cand in (Path(ds["root"]).name if ds.get("root") else None,
                 ds["repo_id"].split("/")[-1] if isinstance(ds.get("repo_id"), str) else None):
        if cand and MIX_RE.match(cand):
            return cand
    return fallback


def mix_label(name: str) -> tuple[str | None, str]:
    m = MIX_RE.match(name)
    if not m:
        return None, name
    return m["task"], f"{int(m['td'])} TD + {int(m['hd'])} HD"


# --- metrics ----------------------------------------------------------------------------------
def best_window(values: list[float], window: int) -> tuple[int, int, float]:
    """(start index, window used, mean) of the best ``window`` consecutive values; the earliest on ties.

    With fewer values than ``window`` the window is all of them.
    """
    if not values:
        raise ValueError("no evaluations")
    w = min(window, len(values))
    best_i, best_mean = 0, -math.inf
    run = sum(values[:w])
    for i in range(len(values) - w + 1):
        if i:
            run += values[i + w - 1] - values[i - 1]
        mean = run / w
        if mean > best_mean + 1e-9:
            best_i, best_mean = i, mean
    return best_i, w, sum(values[best_i:best_i + w]) / w


def summarise_run(run: Path, cfg: ReportConfig, log: Path | None = None, name: str | None = None) -> RunSummary:
    run = Path(run)
    if not run.exists():
        raise FileNotFoundError(f"{run}: no such run directory or log")
    tlog = None
    if run.is_file():  # a training log given directly
        log, tlog = run, parse_train_log(run)
        run_dir = tlog.output_dir if tlog.output_dir and tlog.output_dir.is_dir() else None
    else:
        run_dir = run
        if log is None:
            for cand in (run.with_name(run.name + ".log"), run / "train.log"):
                if cand.is_file():
                    log = cand
                    break
    train_cfg = read_train_config(run_dir) if run_dir else None

    evals: list[Evaluation] = []
    source = None
    if cfg.source in ("auto", "eval_info") and run_dir is not None:
        evals, source = find_eval_infos(run_dir), "eval_info"
    if not evals and cfg.source in ("auto", "log"):
        if log is not None:
            tlog = tlog or parse_train_log(log)
            evals, source = tlog.evaluations, "log"
    if not evals:
        where = f"{EVAL_INFO} under {run_dir}" if run_dir else ""
        raise ValueError(f"{run}: no evaluations found ({where or 'no run directory'}"
                         f"{'; training log ' + str(log) if log else '; no training log (<run>.log, <run>/train.log)'}"
                         f"). Evaluate checkpoints with lerobot-eval --output_dir=<run>/eval/<step>, "
                         "or keep lerobot-train's console log")
    evals = [e for e in evals if not math.isnan(e.pc_success)]
    if not evals:
        raise ValueError(f"{run}: every evaluation has pc_success NaN (no episodes were run)")

    if tlog is None and log is not None:
        tlog = parse_train_log(log)
    num_frames = (tlog.num_frames if tlog and tlog.num_frames else None) or _dataset_frames(train_cfg)
    batch_size = (train_cfg or {}).get("batch_size") or (tlog.batch_size if tlog else None)
    if num_frames and batch_size:
        for e in evals:
            e.epoch = e.step * batch_size / num_frames

    fallback = run_dir.name if run_dir else Path(log).stem
    name = name or _mix_name(train_cfg, fallback)
    task, label = mix_label(name)
    if task is None and train_cfg and (train_cfg.get("env") or {}).get("task"):
        task = train_cfg["env"]["task"]

    values = [e.pc_success for e in evals]
    bi = max(range(len(values)), key=lambda i: (values[i], -i))
    wi, w, wmean = best_window(values, cfg.window)
    note = (f"only {len(values)} evaluation{'s' if len(values) != 1 else ''}: window = all {len(values)}"
            if len(values) < cfg.window else None)
    return RunSummary(
        name=name, task=task, mix=label, run=str(run), source=source, n_evals=len(evals),
        episodes_per_eval=sorted({e.n_episodes for e in evals if e.n_episodes is not None}),
        best=values[bi], best_step=evals[bi].step, best_epoch=evals[bi].epoch,
        window=w, window_mean=wmean, window_start_step=evals[wi].step, window_start_epoch=evals[wi].epoch,
        note=note, num_frames=num_frames, batch_size=batch_size,
        curve=[{"step": e.step, "epoch": e.epoch, "pc_success": e.pc_success} for e in evals],
    )


def _order(rows: list[RunSummary]) -> list[RunSummary]:
    tasks = list(dict.fromkeys(r.task for r in rows))

    def key(ir):
        i, r = ir
        m = MIX_RE.match(r.name)
        pos = PAPER_MIX_ORDER.index((int(m["td"]), int(m["hd"]))) if m and (int(m["td"]), int(m["hd"])) in PAPER_MIX_ORDER else len(PAPER_MIX_ORDER)
        return tasks.index(r.task), pos, i

    return [r for _, r in sorted(enumerate(rows), key=key)]


def build_report(cfg: ReportConfig) -> dict:
    rows = [summarise_run(run, cfg, cfg.logs[i] if cfg.logs else None, cfg.names[i] if cfg.names else None)
            for i, run in enumerate(cfg.runs)]
    seen: dict[str, int] = {}
    for r in rows:
        seen[r.mix] = seen.get(r.mix, 0) + 1
    for r in rows:  # two runs of one mix (e.g. image and low-dim policies): tell them apart
        if seen[r.mix] > 1:
            r.mix = f"{r.mix} [{Path(r.run).name}]"
    rows = _order(rows)
    plot = str(plot_curves(rows, cfg.plot, cfg.plot_x)) if cfg.plot is not None else None
    return {"window": cfg.window, "runs": [asdict(r) for r in rows], "plot": plot}


# --- output -----------------------------------------------------------------------------------
def _fmt_epoch(epoch: float | None, step: int) -> str:
    if epoch is None:
        return f"step {step}"
    return f"{epoch:.0f} (step {step})" if epoch >= 10 else f"{epoch:.2f} (step {step})"


def format_markdown(report: dict) -> str:
    w = report["window"]
    lines = [f"| Task | Mix | Best (%) | Best-{w} mean (%) | Window starts at epoch | Evaluations |",
             "|---|---|---:|---:|---:|---:|"]
    notes = []
    for r in report["runs"]:
        mark = ""
        if r["note"]:
            notes.append(f"{r['mix']} ({r['task'] or r['name']}): {r['note']}")
            mark = " †"
        eps = "/".join(str(n) for n in r["episodes_per_eval"]) or "?"
        lines.append(f"| {r['task'] or ''} | {r['mix']} | {r['best']:.1f} | {r['window_mean']:.1f}{mark} | "
                     f"{_fmt_epoch(r['window_start_epoch'], r['window_start_step'])} | {r['n_evals']} x {eps} ep |")
    if notes:
        lines += ["", "† fewer than " + str(w) + " evaluations, so the window is all of them: " + "; ".join(notes)]
    no_epoch = [r["name"] for r in report["runs"] if r["window_start_epoch"] is None]
    if no_epoch:
        lines += ["", "steps, not epochs, for " + ", ".join(no_epoch) +
                  " (no dataset.num_frames in the log and no dataset meta/info.json / batch_size)"]
    if report.get("plot"):
        lines += ["", f"training curves: {report['plot']}"]
    return "\n".join(lines)


def plot_curves(rows: list[RunSummary], png: Path, x: str = "epoch") -> Path:
    """Success rate vs epoch (``x="epoch"``) or training step, one line per mix, one panel per
    task (a panel with a run whose epochs are unknown is drawn against steps)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    tasks = list(dict.fromkeys(r.task for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        panel = [r for r in rows if r.task == task]
        use_epoch = x == "epoch" and all(p["epoch"] is not None for r in panel for p in r.curve)  # one unit a panel
        for r in panel:
            xs = [p["epoch"] if use_epoch else p["step"] for p in r.curve]
            ax.plot(xs, [p["pc_success"] for p in r.curve], marker="." if len(xs) < 30 else None, label=r.mix)
        ax.set_title(task or "runs")
        ax.set_xlabel("epoch" if use_epoch else "training step")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png

