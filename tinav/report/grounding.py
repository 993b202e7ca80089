"""Does the ERG ground words in objects? ``python -m tinav.analysis grounding ...`` (the ERG issue's probe).

**Isolated probe.** The expert (BG-CMA's waypoint oracle) walks train episodes, then ``val_unseen``
ones; at every decision the detector's node matrix over the predictor's candidate views is kept,
with the episode's instruction. Then only the ERG and a text-keyed attention are trained on the
train decisions, for each :class:`tinav.agent.erg.ERGDesign`: the legacy design, each fix alone and
all together. The text side stands in for Graph-CMA's: the frozen MiniLM token features through a
linear layer (the agent's BiLSTM costs ten times more to train on the CPU, and the probe asks what
the ERG keeps, not what the instruction encoder learns), pooled by attention with a learned query
into ``Ĉ``; then ``Ô``'s weights ``w = softmax_u(Ĉ W_q
(O_u W_k)^T)`` over the categories. The target is the instruction's own words: the loss is
``-log Σ_{u named and detected} w_u`` (``tinav.agent.erg.grounding_loss``, ``mentioned_categories``), plus
λ·L_G between consecutive decisions of an episode, as in training (λ = 1, τ = 0.1).

The figure is **selectivity**: the attention's share on the named categories among the detected ones,
divided by the share they would get under uniform attention over the detected ones (both averaged over
the decisions with a named category detected); 1 is uniform. It is measured on the ``val_unseen``
decisions, before training and after.

**Headroom**, on the expert's ``val_select`` decisions that move to a candidate: how often the
expert's candidate view holds a category the instruction names, how often another candidate's
does, and how often a named category is in the expert's view and in no other (it singles out the
expert's candidate). And how well the frozen RGB CNN's features of a candidate view already tell
those categories apart: a linear probe (256 → U, multi-label) trained on the train decisions' views,
its area under the ROC curve per category on the ``val_select`` views, averaged over the categories
with at least 20 positive and 20 negative views.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from scipy.stats import rankdata
from torch import nn
from tqdm import tqdm

from tinav import cli
from tinav.agent.actors import rollout
from tinav.agent.agents import AgentConfig, batch_text, encode_frozen, text_features, used_view_features
from tinav.agent.candidates import Camera, propose, to_env_actions
from tinav.agent.checkpoint import load_predictor
from tinav.agent.erg import (
    ERG,
    NODE_DIM,
    ERGDesign,
    batched_info_nce,
    detected_pairs,
    grounding_loss,
    label_embeddings,
    mentioned_categories,
)
from tinav.agent.oracles import waypoint_oracle
from tinav.agent.policy import Attention
from tinav.agent.pretrain_rgb import load_rgb_encoder
from tinav.agent.registry import model_spec
from tinav.agent.text import MiniLM
from tinav.data import DatasetFormatError, read_split
from tinav.runtime import init_taichi
from tinav.scene.categories import CATEGORY_NAMES, NUM_CATEGORIES

# The designs the probe trains: the legacy one, each fix alone on it, and all of them (ERGDesign's defaults).
_LEGACY = ERGDesign.legacy()
VARIANTS: dict[str, ERGDesign] = {
    "legacy": _LEGACY,
    "anchor": ERGDesign(anchor=True, labels="sentence", mask=False, lg_on="hidden", scale="scaled"),
    "centred labels": ERGDesign(anchor=False, labels="centred", mask=False, lg_on="hidden", scale="scaled"),
    "mask": ERGDesign(anchor=False, labels="sentence", mask=True, lg_on="hidden", scale="scaled"),
    "L_G on O": ERGDesign(anchor=False, labels="sentence", mask=False, lg_on="objects", scale="scaled"),
    "paper scale": ERGDesign(anchor=False, labels="sentence", mask=False, lg_on="hidden", scale="paper"),
    "anchor + mask": ERGDesign(anchor=True, labels="sentence", mask=True, lg_on="hidden", scale="scaled"),
    "all fixes": ERGDesign(),
}


@dataclass
class Grounding:
    """The ERG's grounding probe: selectivity of the text-keyed object attention, each design; and the headroom."""

    data: Path
    """Dataset folder (benchmark v2: ``DATA_r2r_v2``)."""
    predictor: Path
    """The frozen waypoint predictor (``results/encoders/r2r_v2/waypoint_predictor.pt``)."""
    rgb_encoder: Path
    """The frozen RGB CNN (``results/encoders/r2r_v2/rgb_encoder.pt``), for the headroom's linear probe."""
    out: Path | None = None
    """Write the JSON here (atomically); it is always printed."""
    train_episodes: Annotated[int, cli.at_least(2)] = 600
    """Train episodes the expert walks (the probe's training decisions)."""
    eval_episodes: Annotated[int, cli.at_least(1)] = 300
    """``val_unseen`` episodes (the selectivity's decisions)."""
    select_episodes: Annotated[int, cli.at_least(1)] = 300
    """``val_select`` episodes (the headroom's decisions)."""
    steps: Annotated[int, cli.at_least(1)] = 300
    """Updates of each design's probe."""
    batch: Annotated[int, cli.at_least(2)] = 32
    """Pairs of consecutive decisions per update."""
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    """Which designs (of: legacy, anchor, centred labels, mask, L_G on O, paper scale, anchor + mask, all fixes)."""
    lambda_g: Annotated[float, cli.at_least(0.0)] = 1.0
    """Weight of L_G in the probe's loss."""
    num_envs: Annotated[int, cli.at_least(1)] = 8
    """Episodes walked at a time."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of the detector's noise and of the probes' weights."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads."""


@dataclass
class Decisions:
    """The expert's decisions of one split: each one's episode, node matrix with candidate columns, choice and views."""

    episode: np.ndarray  # (T,)
    nodes: np.ndarray  # (T, U, D + K)
    choice: np.ndarray  # (T,) candidate index, K for STOP
    mask: np.ndarray  # (T, K) valid candidates
    rgb: np.ndarray  # (T, K, 256) the frozen RGB CNN's features of each candidate's view
    next_same: np.ndarray  # (T,) whether decision t + 1 is of the same episode


class _ExpertRecorder:
    """The waypoint oracle over the predictor's candidates, recording every real decision (an actor of :func:`rollout`)."""

    def __init__(self, agent):
        self.agent, self.pending, self.rows = agent, [], []

    def act(self, env, obs, info, fresh):
        agent, n = self.agent, len(fresh)
        rows = np.arange(n)
        view = env.privileged()
        cands = propose(agent.predictor, obs["depth"], agent.cfg.max_candidates, Camera.of(view.sensors))
        nodes = agent.nodes(view, rows, obs, cands)
        choice = waypoint_oracle(view, rows, cands)
        rgb = used_view_features(lambda x: encode_frozen(agent.rgb, x, False), obs["rgb"], cands).numpy()
        ids = np.asarray(info["episode_id"])
        self.pending = [(int(ids[i]), nodes[i], int(choice[i]), cands.mask[i].copy(), rgb[i].astype(np.float16)) for i in rows]
        return to_env_actions(cands, choice)

    def idle(self, actions, rows):
        skip = set(int(r) for r in rows)
        self.rows += [p for i, p in enumerate(self.pending) if i not in skip]
        actions["stop"][rows] = 1
        return actions

    def decisions(self) -> Decisions:
        order = sorted(range(len(self.rows)), key=lambda t: self.rows[t][0])  # stable: each episode's in order
        r = [self.rows[t] for t in order]
        episode = np.array([x[0] for x in r])
        return Decisions(
            episode=episode,
            nodes=np.stack([x[1] for x in r]),
            choice=np.array([x[2] for x in r]),
            mask=np.stack([x[3] for x in r]),
            rgb=np.stack([x[4] for x in r]),
            next_same=np.append(episode[1:] == episode[:-1], False),
        )


def walk(cfg: Grounding, split: str, n: int, agent) -> tuple[Decisions, dict[int, str]]:
    """The expert's decisions on the split's first ``n`` episodes, and their instructions."""
    try:
        episodes = read_split(cfg.data, split)[0][:n]
    except DatasetFormatError as e:
        raise SystemExit(f"{e} (--data {cfg.data})") from None
    spec = agent.spec
    env = spec.make_env(cfg.data, split, min(cfg.num_envs, len(episodes)), agent.cfg.view_size, cfg.threads)
    rec = _ExpertRecorder(agent)
    with torch.no_grad():
        rollout(env, [e.episode_id for e in episodes], rec, progress=True, desc=f"expert {split}")
    env.close()
    return rec.decisions(), {e.episode_id: e.instruction_text for e in episodes}


def named_mask(decisions: Decisions, instruction_of: dict[int, str]) -> np.ndarray:
    """``(T, U)`` bool: the categories each decision's instruction names."""
    names = list(CATEGORY_NAMES)
    by_episode = {e: sorted(mentioned_categories(t, names)) for e, t in instruction_of.items()}
    out = np.zeros((len(decisions.episode), NUM_CATEGORIES), bool)
    for t, e in enumerate(decisions.episode):
        out[t, by_episode[int(e)]] = True
    return out


class _Probe(nn.Module):
    """The ERG and Graph-CMA's text-keyed object attention, with ``Ĉ`` pooled from the projected tokens by a learned query."""

    def __init__(self, labels: np.ndarray, design: ERGDesign, c_dim: int = 256):
        super().__init__()
        self.design = design
        self.erg = ERG(labels, design=design)
        self.text = nn.Linear(labels.shape[1], c_dim)
        self.query = nn.Parameter(torch.randn(c_dim) * 0.1)
        self.attn_c = Attention(c_dim, c_dim)
        self.attn_o = Attention(c_dim, self.erg.out_dim, scaled=design.scale == "scaled")

    def forward(self, nodes: torch.Tensor, tokens: torch.Tensor, tmask: torch.Tensor):
        """``(B, U)`` object attention weights and the ERG's L_G states."""
        erg = self.erg(nodes)
        c = torch.relu(self.text(tokens)) * tmask[..., None]
        c_hat, _ = self.attn_c(self.query.expand(len(c), -1), c, tmask)
        _, w = self.attn_o(c_hat, erg["O"], erg["detected"] if self.design.mask else None)
        return w, erg["G"]


def selectivity(w: np.ndarray, detected: np.ndarray, named: np.ndarray) -> dict:
    """The named share of the attention among the detected categories against the uniform share (see the module docstring)."""
    target = detected & named
    rows = np.flatnonzero(target.any(1))
    if len(rows) == 0:
        return {
            "decisions_with_a_named_detected_category": 0,
            "named_share": float("nan"),
            "named_share_if_uniform": float("nan"),
            "selectivity": float("nan"),
        }
    wd = (w * detected)[rows]
    share = (w * target)[rows].sum(1) / np.maximum(wd.sum(1), 1e-12)
    uniform = target[rows].sum(1) / detected[rows].sum(1)
    return {
        "decisions_with_a_named_detected_category": int(len(rows)),
        "named_share": float(share.mean()),
        "named_share_if_uniform": float(uniform.mean()),
        "selectivity": float(share.mean() / uniform.mean()),
    }


def _weights(probe: _Probe, d: Decisions, feats, batch: int = 256) -> np.ndarray:
    out = []
    with torch.no_grad():
        for b in range(0, len(d.episode), batch):
            sl = slice(b, b + batch)
            tokens, tmask = batch_text(feats, d.episode[sl])
            w, _ = probe(torch.from_numpy(d.nodes[sl]), tokens, tmask)
            out.append(w.numpy())
    return np.concatenate(out)


def train_probe(cfg: Grounding, design: ERGDesign, labels, train: Decisions, named_train, feats_train, evaluate) -> dict:
    """Train one design's probe; its selectivity on the eval decisions before and after, and its losses."""
    torch.manual_seed(cfg.seed)
    probe = _Probe(labels, design)
    before = evaluate(probe)
    opt = torch.optim.Adam(probe.parameters(), lr=1e-3)
    rng = np.random.default_rng(cfg.seed)
    starts = np.flatnonzero(train.next_same)
    detected = train.nodes[..., 2] > 0
    target = torch.from_numpy(detected & named_train)
    losses, lgs, t0 = [], [], time.time()
    for _ in range(cfg.steps):
        t = rng.choice(starts, size=min(cfg.batch, len(starts)), replace=False)
        both = np.concatenate([t, t + 1])
        tokens, tmask = batch_text(feats_train, train.episode[both])
        w, g = probe(torch.from_numpy(train.nodes[both]), tokens, tmask)
        loss = grounding_loss(w, target[both])
        pairs = [detected_pairs(train.nodes[a, :, :NODE_DIM], train.nodes[a + 1, :, :NODE_DIM], rng=rng) for a in t]
        keep = [k for k, p in enumerate(pairs) if len(p) >= 2]
        if cfg.lambda_g > 0 and keep:
            lg = batched_info_nce(g[: len(t)][keep], g[len(t) :][keep], [pairs[k] for k in keep], 0.1)
            loss = loss + cfg.lambda_g * lg
            lgs.append(float(lg.detach()))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    after = evaluate(probe)
    return {
        "design": design.as_dict(),
        "before_training": before,
        "after_training": after,
        "first_loss": float(np.mean(losses[:20])),
        "last_loss": float(np.mean(losses[-20:])),
        "last_loss_g": float(np.mean(lgs[-20:])) if lgs else None,
        "seconds": round(time.time() - t0, 1),
    }


def _auc(score: np.ndarray, positive: np.ndarray) -> float:
    """The area under the ROC curve (Mann-Whitney U over the ranks)."""
    r = rankdata(score)
    p, n = positive.sum(), (~positive).sum()
    return float((r[positive].sum() - p * (p + 1) / 2) / (p * n))


def headroom(cfg: Grounding, train: Decisions, select: Decisions, named_select: np.ndarray) -> dict:
    """How often named objects single out the expert's candidate, and how well the RGB features already tell them apart."""
    k = select.mask.shape[1]
    moves = np.flatnonzero(select.choice < k)
    cand = select.nodes[..., NODE_DIM:] > 0  # (T, U, K): category u detected in candidate j's own view
    in_expert, in_other, singles = [], [], []
    for t in moves:
        j = select.choice[t]
        named = named_select[t]
        here = (cand[t, :, j] & named).any()
        others = [c for c in np.flatnonzero(select.mask[t]) if c != j]
        there = cand[t][:, others] & named[:, None] if others else np.zeros((NUM_CATEGORIES, 0), bool)
        in_expert.append(here)
        in_other.append(there.any())
        singles.append(bool((cand[t, :, j] & named & ~there.any(1)).any()))
    # The RGB CNN's features of each valid candidate view, against which categories that view holds.
    torch.manual_seed(cfg.seed)

    def views(d: Decisions):
        t, j = np.nonzero(d.mask)
        return torch.from_numpy(d.rgb[t, j].astype(np.float32)), torch.from_numpy(d.nodes[t, :, NODE_DIM + j] > 0)

    x_train, y_train = views(train)
    x_val, y_val = views(select)
    mean, std = x_train.mean(0), x_train.std(0) + 1e-6
    lin = nn.Linear(x_train.shape[1], NUM_CATEGORIES)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2, weight_decay=1e-4)
    for _ in range(300):
        loss = nn.functional.binary_cross_entropy_with_logits(lin((x_train - mean) / std), y_train.float())
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        s = lin((x_val - mean) / std).numpy()
    y = y_val.numpy()
    aucs = {CATEGORY_NAMES[u]: _auc(s[:, u], y[:, u]) for u in range(NUM_CATEGORIES) if y[:, u].sum() >= 20 and (~y[:, u]).sum() >= 20}
    named_any = named_select.any(0)
    named_aucs = [a for u, a in ((CATEGORY_NAMES.index(c), a) for c, a in aucs.items()) if named_any[u]]
    return {
        "split": "val_select",
        "moving_decisions": int(len(moves)),
        "named_in_expert_view": float(np.mean(in_expert)) if moves.size else float("nan"),
        "named_in_another_view": float(np.mean(in_other)) if moves.size else float("nan"),
        "named_singles_out_expert_view": float(np.mean(singles)) if moves.size else float("nan"),
        "rgb_probe_views": int(len(y)),
        "rgb_probe_categories": len(aucs),
        "rgb_probe_mean_auc": float(np.mean(list(aucs.values()))) if aucs else float("nan"),
        "rgb_probe_mean_auc_named": float(np.mean(named_aucs)) if named_aucs else float("nan"),
        "rgb_probe_auc": dict(sorted(aucs.items(), key=lambda kv: -kv[1])),
    }


def grounding(cfg: Grounding) -> dict:
    """Walk the splits, train each design's probe, measure the headroom; the JSON document."""
    cli.check_flags(cfg)
    unknown = [v for v in cfg.variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"--variants: unknown {', '.join(map(repr, unknown))} (known: {', '.join(VARIANTS)})")
    cli.check_input_file(cfg.predictor, "--predictor")
    cli.check_input_file(cfg.rgb_encoder, "--rgb-encoder")
    torch.set_num_threads(init_taichi(cfg.threads))
    spec = model_spec("graph-cma+")
    agent = spec.build(AgentConfig(model="graph-cma+", seed=cfg.seed, label_embedding=False), load_predictor(cfg.predictor)[0])
    load_rgb_encoder(agent, cfg.rgb_encoder, "cpu")
    minilm = MiniLM()
    labels = label_embeddings(minilm)
    train, text_train = walk(cfg, "train", cfg.train_episodes, agent)
    val, text_val = walk(cfg, "val_unseen", cfg.eval_episodes, agent)
    select, text_select = walk(cfg, "val_select", cfg.select_episodes, agent)
    feats_train = text_features(minilm, [_Text(e, t) for e, t in text_train.items()], True)
    feats_val = text_features(minilm, [_Text(e, t) for e, t in text_val.items()], True)
    named_train, named_val = named_mask(train, text_train), named_mask(val, text_val)
    detected_val = val.nodes[..., 2] > 0

    def evaluate(probe):
        return selectivity(_weights(probe, val, feats_val), detected_val, named_val)

    probes = {}
    for name in tqdm(cfg.variants, desc="probes"):
        probes[name] = train_probe(cfg, VARIANTS[name], labels, train, named_train, feats_train, evaluate)
    return {
        "kind": "grounding",
        "data": str(cfg.data),
        "train_decisions": int(len(train.episode)),
        "eval_split": "val_unseen",
        "eval_decisions": int(len(val.episode)),
        "detected_per_decision": float(detected_val.sum(1).mean()),
        "steps": cfg.steps,
        "batch": cfg.batch,
        "lambda_g": cfg.lambda_g,
        "seed": cfg.seed,
        "probes": probes,
        "headroom": headroom(cfg, train, select, named_mask(select, text_select)),
    }


@dataclass
class _Text:
    """What :func:`text_features` reads of an episode."""

    episode_id: int
    instruction_text: str
