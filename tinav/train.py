"""Training by imitation: ``python -m tinav.train --model MODEL --data DATA --out RUN``.

Every model (``tinav.agent.registry``) trains through the one loop of ``tinav.training.loop.run_epoch``: the N
rows of one vector env decide together (the agent's own decision step,
``tinav.agent.agents``), the oracle labels each decision, and the executed action is the oracle's
with probability β, else the policy's. Every ``chunk`` steps the loss of those steps is
backpropagated through them (truncated BPTT).

- Waypoint models (``bg-cma``, ``graph-cma``) act in ``tinav/VLNCE-Waypoint-v0``. The waypoint
  predictor is pretrained first (``tinav.agent.pretrain``, unless ``--predictor`` names one); the
  oracle is BG-CMA's (STOP within 1.5 m, else the candidate geodesically closest to the goal),
  with schedule sampling ``β = 0.75^(epoch // 5 + 1)``.
- Low-level models (``cma``, ``law`` and their ``+erg``) act in ``tinav/VLNCE-v0``: the
  shortest-path follower (to the goal, or along the reference path for LAW) as oracle,
  inflection-weighted cross-entropy and DAgger with ``β = 0.75^epoch``.
- The +ERG models add λ·L_G (``tinav.agent.erg.GraphLoss``) to the imitation loss.

The visual encoders are frozen, as BG-CMA freezes its ResNets: depth is the predictor's CNN, and
RGB a small CNN pretrained on simulator labels (``tinav.agent.pretrain_rgb``, unless
``--rgb-encoder`` names one), since no ImageNet ResNet can be had offline. ``--finetune-rgb`` trains
the RGB CNN with the policy instead (the ablation; from scratch, or from ``--rgb-encoder``).

The optimizer is the model's: AdamW for the waypoint models (BG-CMA's recipe) at lr 1e-3 (BG-CMA's 1e-4 with
the 20 times fewer updates that fit here did not learn to read the instruction; see ``tinav.agent.registry``),
Adam with lr 2.5e-4 for the low-level ones (VLN-CE's).

Determinism and resume: every epoch re-seeds its environments and its sampling from
``(seed, epoch, rank)``, and a checkpoint is written atomically after each epoch with the model,
the optimizer and the epoch, so ``--resume`` continues exactly where the last epoch ended.

Scale-out: under ``torchrun --nproc_per_node N`` each rank owns its own vector env and seeds
(``tinav.distributed``); rank 0 evaluates, logs and writes checkpoints.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path

import torch

from tinav import cli
from tinav.agent.agents import text_features
from tinav.agent.checkpoint import load_predictor, read_checkpoint, save_checkpoint
from tinav.agent.pretrain import RUN_SIZES as PREDICTOR_SIZES
from tinav.agent.pretrain import PretrainConfig, pretrain, pretrain_once
from tinav.agent.pretrain_rgb import RUN_SIZES as RGB_SIZES
from tinav.agent.pretrain_rgb import RGBPretrainConfig, load_rgb_encoder, pretrain_rgb, read_rgb_encoder
from tinav.agent.registry import model_spec
from tinav.agent.store import FeatureStore, InstructionTable, open_store, store_meta, store_phase
from tinav.agent.text import MiniLM
from tinav.data import SceneStore, check_episodes, read_split, split_path
from tinav.distributed import Dist
from tinav.io import append_line, atomic_write, strict_json
from tinav.runtime import init_taichi
from tinav.training.config import RESUME_KEYS, TrainConfig, config_defaults, config_dict, config_yaml
from tinav.training.loop import evaluate, make_optimizer, run_epoch, store_epoch
from tinav.viz.plots import learning_curve


# ---------------------------------------------------------------------------------------------
# Plumbing
# ---------------------------------------------------------------------------------------------
def _predictor(cfg: TrainConfig, dist: Dist | None = None) -> Path:
    """The frozen waypoint predictor's file: ``--predictor``, or one pretrained into the run folder first."""
    path = cfg.predictor
    if path is None:
        path = cfg.out / "predictor" / "waypoint_predictor.pt"
        pretrain_once(pretrain, PretrainConfig, path, PREDICTOR_SIZES[cfg.preset], cfg, dist)
    return path


def _rgb_encoder(cfg: TrainConfig, dist: Dist | None = None) -> Path | None:
    """The RGB encoder to start from: ``--rgb-encoder``, one pretrained into the run folder, or None (from scratch)."""
    if cfg.rgb_encoder is not None or cfg.finetune_rgb:
        return cfg.rgb_encoder
    path = cfg.out / "rgb" / "rgb_encoder.pt"
    pretrain_once(pretrain_rgb, RGBPretrainConfig, path, RGB_SIZES[cfg.preset], cfg, dist)
    return path


def _store(cfg: TrainConfig, agent, predictor: Path, rgb: Path | None, train_eps: list) -> FeatureStore:
    """The run's feature store (``--store``, or ``out/store``)."""
    st, train_split = cfg.store_sizes, split_path(cfg.data, "train")
    meta = store_meta(agent, train_split, cfg.view_size, cfg.store_dtype, st.p, predictor, rgb, cfg.detector, cfg.seed)
    return open_store(cfg.store or cfg.out / "store", meta, cfg.store_sizes, train_eps)


# ---------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------
def _resume(cfg: TrainConfig, agent, opt, last: Path, log_path: Path, dist: Dist) -> tuple[int, float]:
    """Load ``last`` into the agent and the optimizer; the epoch to start at and the best selection SPL so far."""
    if not last.exists():
        raise SystemExit(f"--resume: {last} does not exist")
    ck = read_checkpoint(last, cfg.device)
    try:
        mine = config_dict(cfg)
        theirs = {"lr_schedule": "constant", **ck["config"]}  # a run from before the option had a constant lr
        for key in RESUME_KEYS:
            if key in theirs and theirs[key] != mine[key]:
                hint = f"; pass --lr-schedule {theirs[key]} to continue it" if key == "lr_schedule" else ""
                raise ValueError(f"field 'config.{key}' is {theirs[key]!r}, this run has {mine[key]!r}{hint}")
        span, mine_span = (theirs.get("sizes") or {}).get("epochs"), mine["sizes"]["epochs"]
        if mine["lr_schedule"] == "cosine" and span is not None and span != mine_span:  # the cosine spans the run's epochs
            raise ValueError(f"field 'config.sizes.epochs' is {span!r}, this run has {mine_span!r} (a cosine lr spans the run's epochs)")
        agent.load_state_dict(ck["agent"])
        opt.load_state_dict(ck["optimizer"])
        start, best = ck["epoch"], ck["best_spl"]
    except Exception as e:
        first = str(e).splitlines()[0] if str(e) else ""
        raise SystemExit(f"{last}: cannot resume from this checkpoint ({type(e).__name__}: {first})") from None
    # Log rows of an epoch whose checkpoint was never written are dropped (it is rerun).
    if log_path.exists() and dist.main:
        kept = [line for line in log_path.read_text().splitlines() if line.strip() and json.loads(line)["epoch"] <= start]
        atomic_write(log_path, "".join(f"{line}\n" for line in kept))
    return start, best


def check(cfg: TrainConfig) -> None:
    """Check the flags, the named files and the run folder before any work (one-line errors)."""
    cli.check_flags(cfg)
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device here")
    cli.check_output_folder(cfg.out, "--out")
    cli.check_input_file(cfg.predictor, "--predictor")
    cli.check_input_file(cfg.rgb_encoder, "--rgb-encoder")
    if cfg.resume and not (cfg.out / "last.pt").exists():
        raise SystemExit(f"--resume: {cfg.out / 'last.pt'} does not exist")
    if cfg.loop == "store":
        if model_spec(cfg.model).store_presets is None:
            raise SystemExit(f"--loop store: {cfg.model} trains online only (the store is for the low-level models)")
        if cfg.finetune_rgb:
            raise SystemExit("--finetune-rgb: a feature store holds the frozen encoder's features; use --loop online")
        if cfg.store is not None and cfg.store.exists() and not (cfg.store / "meta.json").exists():
            raise SystemExit(f"--store {cfg.store}: exists and is not a feature store (no meta.json)")


def selection_split(data: Path, log_path: Path | None = None) -> str:
    """The split ``best.pt`` is picked on: ``val_select`` where the dataset has one (benchmark v2), else ``val_unseen``.

    So that the numbers reported on val_unseen are not chosen on val_unseen. A resumed run
    (``log_path``: its log) keeps the split its earlier epochs were picked on (``val_unseen`` for a
    log written before this choice existed).
    """
    if log_path is not None and log_path.exists():
        for line in log_path.read_text().splitlines():
            if line.strip():
                return json.loads(line).get("select_split", "val_unseen")
    if split_path(data, "val_select").exists() and read_split(data, "val_select")[0]:
        return "val_select"
    return "val_unseen"


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) training; return the last log row."""
    check(cfg)
    dist = Dist(cfg.device)
    torch.set_num_threads(init_taichi(cfg.threads))
    spec = model_spec(cfg.model)
    last, log_path = cfg.out / "last.pt", cfg.out / "log.jsonl"
    # --- data and models --------------------------------------------------------------------
    train_eps, _ = read_split(cfg.data, "train")  # before pretraining: a bad dataset fails at once
    select = selection_split(cfg.data, log_path if cfg.resume else None)
    val_eps, _ = read_split(cfg.data, select)
    # The train env checks every train episode against its house, and the evaluated val episodes
    # are checked here: a refused episode fails now, not after pretraining or a whole epoch.
    env = spec.make_env(cfg.data, "train", cfg.sizes.num_envs, cfg.view_size, cfg.threads)
    check_episodes(val_eps[: cfg.sizes.eval_episodes], SceneStore(Path(cfg.data) / "scenes"), str(split_path(cfg.data, select)))
    if cfg.predictor is not None:
        load_predictor(cfg.predictor)  # a refused --predictor or --rgb-encoder, too, fails before the run folder exists
    if cfg.rgb_encoder is not None:
        read_rgb_encoder(cfg.rgb_encoder, cfg.device)
    cfg.out.mkdir(parents=True, exist_ok=True)  # only now: a refused dataset leaves no empty run folder
    if dist.main and not (cfg.resume and (cfg.out / "config.yaml").exists()):
        atomic_write(cfg.out / "config.yaml", config_yaml(cfg))
    board = tensorboard_writer(cfg) if dist.main else None
    if cfg.loop == "store" and dist.world > 1:
        raise SystemExit("--loop store: runs in one process (use --loop online under torchrun)")
    predictor_path = _predictor(cfg, dist)
    rgb_path = _rgb_encoder(cfg, dist)
    minilm = MiniLM()
    # Episode ids restart in every split: keep one feature table per split.
    train_feats = text_features(minilm, train_eps, progress=dist.main) if cfg.loop == "online" else None
    val_feats = text_features(minilm, val_eps[: cfg.sizes.eval_episodes], progress=dist.main)
    torch.manual_seed(cfg.seed)
    agent = spec.build(cfg.agent_config(), load_predictor(predictor_path)[0])
    if rgb_path is not None:
        load_rgb_encoder(agent, rgb_path, cfg.device)
    dist.broadcast(agent.params)
    opt = make_optimizer(cfg, agent.params)
    start, best = 0, -1.0
    if cfg.resume:
        start, best = _resume(cfg, agent, opt, last, log_path, dist)
    store = _store(cfg, agent, predictor_path, rgb_path, train_eps) if cfg.loop == "store" else None
    table = InstructionTable(minilm)
    row: dict = {}
    # --- epochs -------------------------------------------------------------------------------
    for epoch in range(start, cfg.sizes.epochs):
        t0 = time.time()
        if store is None:
            stats = run_epoch(cfg, agent, opt, env, train_feats, epoch, dist)
        else:
            # VLN-CE's recipe: teacher-forced frames first, then each DAgger iteration's, trained over as a whole.
            data = store_phase(agent, env, store, train_eps, table, epoch, cfg.store_sizes, cfg.seed, cfg.preset != "quick")
            r = cfg.store_sizes.round_of(epoch)
            stats = store_epoch(cfg, agent, opt, data, table.feats, epoch)
            stats.update(round=r, beta=cfg.store_sizes.beta(r), store_frames=data.frames, store_mib=round(data.nbytes / 2**20, 1))
        if dist.world > 1:
            # Each rank learns from its own episodes; the averaged updates keep the weights equal.
            stats["rank_losses"] = dist.gather(stats["loss"])
            stats["rank_weight_spread"] = dist.spread(agent.params)
            stats["world_size"] = dist.world
        if dist.main:
            val = evaluate(cfg, agent, select, cfg.sizes.eval_episodes, val_feats, cfg.sizes.num_envs)
            row = {"epoch": epoch + 1, **stats, "select_split": select, **{f"{select}_{k}": v for k, v in val.items()}}
            row["seconds"] = round(time.time() - t0, 1)
            append_line(log_path, strict_json(row))
            if board is not None:
                for key, value in row.items():
                    if isinstance(value, (int, float)) and not isinstance(value, bool) and key != "epoch":
                        board.add_scalar(key, value, row["epoch"])
                board.flush()
            if val.get("spl", -1.0) > best:
                best = val["spl"]
                save_checkpoint(cfg.out / "best.pt", agent, opt, epoch + 1, best, config_dict(cfg), dist.world)
            save_checkpoint(last, agent, opt, epoch + 1, best, config_dict(cfg), dist.world)
            learning_curve(log_path, cfg.out / "curve.png")
        dist.barrier()
    dist.close()
    if board is not None:
        board.close()
    return row


def tensorboard_writer(cfg: TrainConfig):
    """A TensorBoard ``SummaryWriter`` on ``out/tensorboard``, or None (``--no-tensorboard``, or no tensorboard package)."""
    if not cfg.tensorboard:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter  # lazy: the optional tensorboard extra
    except ImportError:
        print("note: TensorBoard events not written (pip install 'tinav[tensorboard]'); log.jsonl has every row", file=sys.stderr)
        return None
    return SummaryWriter(str(cfg.out / "tensorboard"))


def resume_command(argv: list[str]) -> str:
    """The command line that continues the run ``argv`` (this process's arguments) from its ``last.pt``."""
    args = [a for a in argv if a != "--resume"]
    return shlex.join([Path(sys.executable).name, "-m", "tinav.train", *args, "--resume"])


def main(cfg: TrainConfig) -> dict:
    """Train and print the last log row (on rank 0; the other ranks of a torchrun job print nothing).

    Ctrl-C ends the run with one line on stderr naming its ``last.pt`` and the command that resumes
    it (exit status 130, as a shell reports an interrupted command); nothing half-written is left.
    """
    try:
        last_row = train(cfg)
    except KeyboardInterrupt:
        tqdm = sys.modules.get("tqdm")
        for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
            bar.close()
        last = cfg.out / "last.pt"
        if last.exists():
            print(f"interrupted: {last} holds the last finished epoch; resume with: {resume_command(sys.argv[1:])}", file=sys.stderr)
        else:
            print(f"interrupted before the first epoch ended: no checkpoint in {cfg.out} to resume from", file=sys.stderr)
        raise SystemExit(130) from None
    if last_row:
        print(strict_json(last_row))
    return last_row


if __name__ == "__main__":
    cli.run(main, TrainConfig, defaults=config_defaults)
