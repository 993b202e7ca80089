"""The imitation loop of every model: one epoch online (:func:`run_epoch`) or over a feature store (:func:`store_epoch`).

The N rows of one vector env decide together (the agent's own decision step, ``tinav.agent.agents``),
the oracle labels each decision, and the executed action is the oracle's with probability β, else the
policy's. Every ``chunk`` steps the loss of those steps is backpropagated through them (truncated BPTT,
:class:`Updater`); the learning rate follows :func:`scheduled_lr`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tqdm import tqdm

from tinav import timing
from tinav.agent.actors import PolicyActor, rollout
from tinav.agent.erg import GraphLoss, NamedCategories, grounding_loss
from tinav.agent.registry import model_spec
from tinav.agent.store import StoreData, StoreReplay
from tinav.distributed import Dist
from tinav.metrics import aggregate
from tinav.training.config import TrainConfig


def scheduled_lr(cfg: TrainConfig, epoch: int, t: int, total: int) -> float:
    """The learning rate of the update after step ``t`` (of ``total``) of ``epoch`` (0-based), by ``cfg.lr_schedule``.

    The cosine falls from ``cfg.lr`` at the run's start to ``cfg.lr / 10`` at its last update.
    """
    if cfg.lr_schedule == "constant":
        return cfg.lr
    done = min((epoch + (t + 1) / max(total, 1)) / cfg.sizes.epochs, 1.0)
    end = cfg.lr / 10
    return end + 0.5 * (cfg.lr - end) * (1.0 + math.cos(math.pi * done))


def make_optimizer(cfg: TrainConfig, params) -> torch.optim.Optimizer:
    """The model's optimizer: AdamW (BG-CMA) or Adam (VLN-CE), at ``cfg.lr``."""
    kind = torch.optim.AdamW if model_spec(cfg.model).optimizer == "adamw" else torch.optim.Adam
    return kind(params, lr=cfg.lr)


def epoch_seeds(cfg: TrainConfig, epoch: int, n: int, rank: int) -> list[int]:
    """The seeds of the ``n`` env rows of ``epoch`` on ``rank``."""
    # One independent seed per row, epoch and rank: consecutive integers would let row i of
    # epoch e+1 replay row i+1 of epoch e.
    key = [cfg.seed, epoch] + ([rank] if rank else [])
    return [int(x) for x in np.random.SeedSequence(key).generate_state(n)]


class Updater:
    """Accumulates the loss of ``chunk`` steps, then backpropagates, averages over ranks and steps."""

    def __init__(self, cfg: TrainConfig, agent, opt, dist: Dist, epoch: int, total: int | None = None):
        self.cfg, self.agent, self.opt, self.dist, self.epoch = cfg, agent, opt, dist, epoch
        self.total = cfg.sizes.steps_per_epoch if total is None else total  # the epoch's steps
        self.loss, self.steps, self.losses = 0.0, 0, []
        self.bad: tuple[int, float] | None = None

    def _stop(self):
        where = f"at epoch {self.epoch + 1}, step {self.bad[0]}" if self.bad else "on another rank"
        value = f"{self.bad[1]}" if self.bad else "non-finite"
        raise SystemExit(f"training: loss became {value} {where}; lower --lr or check the data")

    def add(self, loss, t: int) -> bool:
        """Add step ``t``'s loss; True when an update was made (detach the recurrent state then)."""
        if not torch.isfinite(loss) and self.bad is None:
            self.bad = (t, loss.item())
            if self.dist.world == 1:
                self._stop()
        if self.bad is None:
            self.loss = self.loss + loss
            self.steps += 1
        if (t + 1) % self.cfg.chunk and t + 1 != self.total:
            return False
        if self.dist.world > 1:  # every rank stops together (one rank alone would leave the others in all_reduce)
            flag = torch.tensor([0.0 if self.bad is None else 1.0], device=self.dist.device)
            self.dist.dist.all_reduce(flag, op=self.dist.dist.ReduceOp.MAX)
            if flag.item() > 0:
                self._stop()
        if self.steps == 0:
            return False
        self.opt.zero_grad()
        with timing.section("backward"):
            (self.loss / self.steps).backward()
        with timing.section("optimizer"):
            self.dist.average_gradients(self.agent.params)
            torch.nn.utils.clip_grad_norm_(self.agent.params, 5.0)
            for group in self.opt.param_groups:
                group["lr"] = scheduled_lr(self.cfg, self.epoch, t, self.total)
            self.opt.step()
        self.losses.append(float(self.loss.item()))
        self.loss, self.steps = 0.0, 0
        return True

    def mean(self) -> float:
        return float(np.sum(self.losses) / max(self.total, 1))


def imitation_loss(decision, target: np.ndarray, w: torch.Tensor, lg: GraphLoss | None, same_episode: np.ndarray, rng):
    """One step's loss: the ``w``-weighted cross-entropy against the oracle's ``target``, plus λ·L_G for +ERG agents.

    The cross-entropy is normalised by the step's weights; L_G runs over the rows still in the same episode.
    """
    per_row = torch.nn.functional.cross_entropy(decision.logits, torch.from_numpy(target), reduction="none")
    loss = (per_row * w).sum() / w.sum().clamp(min=1.0)
    if lg is not None:
        with timing.section("L_G"):
            loss = loss + lg.step(decision.nodes, decision.attention["erg"]["G"], same_episode, rng)
    return loss


def run_epoch(cfg: TrainConfig, agent, opt, env, text_feats, epoch: int, dist: Dist | None = None) -> dict:
    """One epoch of imitation, for every model; returns the mean loss, the oracle agreement, β (and L_G for +ERG)."""
    dist = dist or Dist(cfg.device)
    torch.manual_seed(cfg.seed * 1000 + epoch + 7919 * dist.rank)
    rng = np.random.default_rng([cfg.seed, epoch] + ([dist.rank] if dist.rank else []))
    n, rows = env.num_envs, np.arange(env.num_envs)
    obs, info = env.reset(seed=epoch_seeds(cfg, epoch, n, dist.rank))
    roll = agent.rollout(n, text_feats)
    # Autoreset is NEXT_STEP: the step after an episode ends only resets it (its action is
    # ignored, so it carries no loss), and the step after that starts the new episode.
    pending = np.zeros(n, dtype=bool)
    fresh = np.ones(n, dtype=bool)
    beta = agent.teacher_beta(epoch)
    lg = GraphLoss(cfg.lambda_g, cfg.tau) if agent.spec.with_erg else None
    upd = Updater(cfg, agent, opt, dist, epoch)
    named = NamedCategories() if cfg.grounding_loss else None
    agree, grounding = [], []
    quiet = cfg.preset == "quick" or not dist.main
    for t in tqdm(range(cfg.sizes.steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.sizes.epochs}", leave=False, disable=quiet):
        view = env.privileged()
        decision = roll.decide(view, obs, info, fresh)
        with timing.section("oracle"):
            target = roll.oracle(view, rows, fresh)
        w = torch.from_numpy(roll.weights(target, fresh) * ~pending).float()
        loss = imitation_loss(decision, target, w, lg, ~fresh & ~pending, rng) + roll.aux_loss(decision, w)
        if named is not None:
            loss = loss + cfg.grounding_loss * _grounding_term(decision, named.of(view.episode) & ~pending[:, None], grounding)
        greedy = decision.logits.argmax(-1).numpy()
        agree.append(float(np.mean((greedy == target)[~pending])) if (~pending).any() else np.nan)
        act = np.where(rng.random(n) < beta, target, greedy)
        with timing.section("env: other (python)"):
            obs, _, term, trunc, info = env.step(roll.act(act))
        fresh, pending = pending, term | trunc
        if upd.add(loss, t):
            roll.detach()
            if lg is not None:
                lg.detach()
    out = {"loss": upd.mean(), "oracle_agreement": float(np.nanmean(agree)), "beta": beta}
    if lg is not None:
        out["loss_g"] = lg.mean()
    if named is not None:
        out["loss_grounding"] = float(np.mean(grounding)) if grounding else float("nan")
    return out


def _grounding_term(decision, named: np.ndarray, log: list) -> torch.Tensor:
    """The auxiliary grounding loss of one decision (``named``: ``(N, U)`` the categories each row's instruction names)."""
    w = decision.attention["objects_text"]
    target = torch.from_numpy(named).to(w.device) & decision.attention["erg"]["detected"].to(w.device)
    loss = grounding_loss(w, target)
    if target.any():
        log.append(float(loss.item()))
    return loss.cpu()


def store_epoch(cfg: TrainConfig, agent, opt, data: StoreData, text_feats, epoch: int) -> dict:
    """One epoch over a feature store: every stored frame once, ``lanes`` episodes side by side, in a seeded order.

    The loss and the updates are the online loop's (:func:`imitation_loss`, truncated backpropagation
    every ``chunk`` steps); only the frames come from the store instead of the envs.
    """
    torch.manual_seed(cfg.seed * 1000 + epoch)
    rng = np.random.default_rng([cfg.seed, epoch])
    lanes = cfg.store_sizes.lanes
    replay = StoreReplay(data, lanes, rng.permutation(len(data.episode_id)))
    roll = agent.rollout(lanes, text_feats)
    lg = GraphLoss(cfg.lambda_g, cfg.tau) if agent.spec.with_erg else None
    upd = Updater(cfg, agent, opt, Dist(cfg.device), epoch, total=len(replay))
    agree = []
    steps = tqdm(replay, desc=f"epoch {epoch + 1}/{cfg.sizes.epochs} (store)", leave=False, disable=cfg.preset == "quick")
    for t, step in enumerate(steps):
        decision = replay.decide(roll, step)
        target = data.oracle[step.frame]
        loss = imitation_loss(decision, target, torch.from_numpy(step.weight), lg, ~step.fresh & step.active, rng)
        if step.active.any():
            agree.append(float(np.mean((decision.logits.argmax(-1).numpy() == target)[step.active])))
        if upd.add(loss, t):
            roll.detach()
            if lg is not None:
                lg.detach()
    out = {"loss": upd.mean(), "oracle_agreement": float(np.mean(agree)) if agree else float("nan")}
    if lg is not None:
        out["loss_g"] = lg.mean()
    return out


def evaluate(cfg: TrainConfig, agent, split: str, episodes: int, text_feats, num_envs: int = 8) -> dict:
    """Greedy rollouts of the first ``episodes`` of ``split`` (batched, under the preset's step cap); the aggregated VLN-CE metrics."""
    env = agent.spec.make_env(cfg.data, split, min(num_envs, episodes), cfg.view_size, cfg.threads, cfg.sizes.eval_max_steps)
    ids = [e.episode_id for e in env.source.episodes[:episodes]]
    return aggregate(rollout(env, ids, PolicyActor(agent, text_feats), progress=cfg.preset != "quick", desc=f"eval {split}"))
