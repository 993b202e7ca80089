"""Why two agents differ: ``python -m tinav.analysis {compare,attention,curves,headings,readme} ...``.

``compare`` reads the eval JSON of two agents (several training seeds each, grouped by ``--name`` as in
``tinav.results``) and measures, on the same episodes:

- the gap in SR and SPL between the means over each agent's seeds, each seed's numbers, and a 95 % interval
  from a hierarchical bootstrap (:func:`hierarchical_interval`): each draw resamples each agent's training seeds,
  then the paths (``--by path``, the default: a path's instructions share one trajectory and its houses' layout,
  so its episodes are not independent), or the houses (``--by house``), or the episodes (``--by episode``, the
  old interval, which speaks only of the episode sample and is too narrow); the episode-level interval is kept
  beside it (``delta_SR_95_episodes``);
- the paired outcomes: episodes only one of the two agents succeeds on, over the training seeds both have
  (seed 0 against seed 0, ...), with the exact two-sided sign test (McNemar) on them; and the same over the
  paths (``paired_paths``): a path counts for the agent whose successes on its episodes, summed over the seed
  pairs, are more, and the sign test runs over those paths;
- where the failures come from: the decision or step cap (``steps`` at the env's limit), the oracle success
  that did not end in success (reached the goal's 3 m, then left or did not stop);
- how much the trajectory depends on the instruction: the share of paths (with ≥ 2 instructions) whose rows are
  identical over all their instructions (same steps, TL and NE), so the agent ignored the words.

``attention`` plays a ``bg-cma`` or ``graph-cma`` checkpoint over episodes and measures how selective its
attention is:

- over the words, ``Ĉ = Attn(h, C)``: its entropy over ``log L`` (``L`` the instruction's tokens; 1 is
  uniform) and its peak, the largest weight times ``L`` (1 is uniform; 5 means the most attended token gets
  five times a uniform share);
- for ``graph-cma``, over the objects (``Ô = Attn(Ĉ, O)``, the text-keyed one, and ``Ō = Attn(h, O)``): the
  share of the attention over the detected categories that goes to the categories the instruction names,
  against the share those categories would get if attention were uniform over the detected ones; the spread
  (standard deviation over the ``U`` categories) of ``Ô``'s scores, which a softmax needs to be selective: it is
  that of the log weights; and the mean norms of the rows of ``O`` (detected and undetected categories), of the
  keys of the detected ones and of the label embeddings, on the first 512 decisions' node matrices.

``curves`` reads training logs (``log.jsonl``) and says whether each run's selection curve has settled: the
selection SR and SPL per epoch, the epoch ``best.pt`` holds (the highest selection SPL, as training picks it), and
over the last third of the epochs the largest move of the SR between consecutive epochs, its range and its mean,
with the run's wall time (the sum of the epochs' ``seconds``, the selection evaluations included).

``headings`` reads the low-level ``forward`` baseline's evals at fixed start turns (``tinav.eval --agent forward
--level low --forward-turns K``, K = 0..23: every start turned by ``15 K`` degrees) and gives its SR at each heading
and their mean, the expected SR of VLN-CE's hand-crafted agent (a uniformly random heading, then the forward
steps), without the noise of one heading per path; its 95 % bootstrap interval resamples the paths, since a
path's instructions share one trajectory.

``readme`` renders the committed analysis JSON into the README's ``analysis`` section.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
import tyro

from tinav import cli
from tinav.agent.actors import PolicyActor, rollout
from tinav.agent.agents import text_features
from tinav.agent.erg import mentioned_categories
from tinav.agent.registry import MAX_LOW_LEVEL_STEPS, MODELS
from tinav.agent.text import MiniLM
from tinav.data import DatasetFormatError, read_split, split_path
from tinav.io import atomic_write, replace_section, strict_json
from tinav.report.analysis_tables import render, render_curves
from tinav.report.curves import curves
from tinav.report.explain import waypoint_session
from tinav.report.grounding import Grounding, grounding
from tinav.report.results import load_results
from tinav.scene.categories import CATEGORY_NAMES


@dataclass
class Compare:
    """Compare two agents' eval JSON episode by episode."""

    folder: Annotated[Path, tyro.conf.Positional]
    """Folder of eval JSON files (one split's, or searched recursively)."""
    base: str
    """Row name of the reference agent (``--name`` of its evals), e.g. ``bg-cma``."""
    other: str
    """Row name of the agent compared with it, e.g. ``graph-cma``."""
    data: Path
    """Dataset folder (for each episode's path id)."""
    split: str = "val_unseen"
    """Which split."""
    out: Path | None = None
    """Write the JSON here (atomically); it is always printed."""
    bootstrap: Annotated[int, cli.at_least(1)] = 2000
    """Bootstrap draws."""
    by: Literal["path", "house", "episode"] = "path"
    """What the bootstrap resamples after the seeds: paths (trajectory ids), houses (scene ids) or episodes."""
    skip_first: Annotated[int, cli.at_least(0)] = 0
    """Leave out the split's first N episodes: those a run's checkpoint selection saw (its preset's ``eval_episodes``:
    500 for the waypoint models, 100 over the store), so that two checkpoints of one run chosen on them compare on
    episodes neither choice saw."""


@dataclass
class Attention:
    """How selective a waypoint agent's attention over the words (and Graph-CMA's over the objects) is."""

    checkpoint: Path
    """A trained ``bg-cma`` or ``graph-cma`` checkpoint."""
    data: Path
    """Dataset folder."""
    split: str = "val_unseen"
    """Which split."""
    episodes: Annotated[int, cli.at_least(1)] = 200
    """The split's first N episodes."""
    num_envs: Annotated[int, cli.at_least(1)] = 8
    """Episodes run at a time."""
    name: str | None = None
    """Label of the result (default: the checkpoint's run folder)."""
    out: Path | None = None
    """Write the JSON here (atomically); it is always printed."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads."""


@dataclass
class Curves:
    """How settled training runs' selection curves are, from their ``log.jsonl``."""

    logs: Annotated[list[Path], tyro.conf.Positional]
    """Training logs (``runs/RUN/log.jsonl``, or their copies in ``results/training/``)."""
    out: Path | None = None
    """Write the JSON here (atomically); it is always printed."""
    readme: Path | None = None
    """Also write the table into this README's ``curves`` section."""


@dataclass
class Headings:
    """The low-level forward baseline's SR over the start headings, from its evals at each ``--forward-turns``."""

    folder: Annotated[Path, tyro.conf.Positional]
    """Folder of the ``forward`` evals, one per ``--forward-turns`` value, all of one split."""
    data: Path
    """Dataset folder (for each episode's path id)."""
    split: str = "val_unseen"
    """Which split."""
    out: Path | None = None
    """Write the JSON here (atomically); it is always printed."""
    bootstrap: Annotated[int, cli.at_least(1)] = 2000
    """Bootstrap resamples of the paths."""


@dataclass
class Readme:
    """Render analysis JSON files into the README's analysis section."""

    folder: Annotated[Path, tyro.conf.Positional]
    """Folder of ``compare`` and ``attention`` JSON files."""
    readme: Path = Path("docs/results.md")
    """The Markdown file to rewrite (the README's tables now live in ``docs/``)."""
    section: str = "analysis"
    """Which section (between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``)."""
    files: tuple[str, ...] = ()
    """Render only the files whose path under the folder matches one of these globs (``fixed_vs_*``); default: all."""


def _step_cap(model: str | None) -> int:
    """The step cap of an eval file's agent: its model's, or the low-level env's for the baselines."""
    return MODELS[model].step_cap if model in MODELS else MAX_LOW_LEVEL_STEPS


def _by_seed(results: list[dict], name: str, split: str, folder: Path) -> dict[int, dict]:
    docs = [r for r in results if r["name"] == name and r["split"] == split]
    if not docs:
        raise SystemExit(f"{folder}: no {split} eval JSON named {name!r} (the --name given to tinav.eval)")
    return {int(d.get("train_seed", 0)): d for d in docs}


def _rows(doc: dict) -> dict[int, dict]:
    return {int(r["episode_id"]): r for r in doc["episodes"]}


def instruction_invariance(rows: dict[int, dict], trajectory_of: dict[int, int]) -> float:
    """Share of paths with ≥ 2 instructions whose episode rows (steps, TL, NE) are identical for all of them."""
    paths: dict[int, list[tuple]] = {}
    for eid, r in rows.items():
        key = (int(r["steps"]), round(float(r["trajectory_length"]), 4), round(float(r["navigation_error"]), 4))
        paths.setdefault(trajectory_of[eid], []).append(key)
    multi = [v for v in paths.values() if len(v) >= 2]
    if not multi:
        return float("nan")
    return float(np.mean([len(set(v)) == 1 for v in multi]))


def sign_test(only_base: int, only_other: int) -> float:
    """Exact two-sided sign test (McNemar) on the discordant pairs."""
    from scipy.stats import binomtest

    n = only_base + only_other
    return 1.0 if n == 0 else float(binomtest(only_other, n, 0.5).pvalue)


def _profile(doc: dict, rows: dict[int, dict], ids: list[int], trajectory_of: dict[int, int]) -> dict:
    cap = _step_cap(doc.get("model"))
    success = np.array([rows[e]["success"] for e in ids])
    oracle = np.array([rows[e]["oracle_success"] for e in ids])
    steps = np.array([rows[e]["steps"] for e in ids])
    return {
        "file": doc["_path"],
        "train_seed": doc.get("train_seed"),
        "SR": float(success.mean()),
        "SPL": float(np.mean([rows[e]["spl"] for e in ids])),
        "OSR": float(oracle.mean()),
        "TL": float(np.mean([rows[e]["trajectory_length"] for e in ids])),
        "step_cap": cap,
        "hit_cap": float(np.mean(steps >= cap)),
        "near_goal_but_failed": float(np.mean((oracle > 0) & (success == 0))),
        "same_trajectory_for_all_instructions": instruction_invariance({e: rows[e] for e in ids}, trajectory_of),
    }


def hierarchical_interval(
    base: np.ndarray, other: np.ndarray, cluster: np.ndarray, draws: int, seed: int = 0, level: float = 0.95
) -> tuple[list[float], np.ndarray]:
    """The ``level`` interval of the gap ``mean(other) - mean(base)`` under a seeds-then-clusters bootstrap.

    Args:
        base: ``(S_b, E)`` one value per training seed and episode (success, SPL, ...).
        other: ``(S_o, E)`` the other agent's, on the same episodes.
        cluster: ``(E,)`` each episode's cluster (its path or house; ``arange(E)``: the episodes themselves).
        draws: bootstrap draws.
        seed: the draws' seed.
        level: the interval's coverage.

    Each draw takes ``S_b`` of base's seeds and ``S_o`` of other's with replacement, and as many clusters as there
    are with replacement; the gap is the mean over the drawn clusters' episodes of the drawn other seeds' mean less
    the drawn base seeds' mean. Returns the interval and the draws' gaps.
    """
    rng = np.random.default_rng(seed)
    _, inv = np.unique(cluster, return_inverse=True)
    c = inv.max() + 1
    counts = np.bincount(inv, minlength=c)
    sums_b = np.stack([np.bincount(inv, weights=row, minlength=c) for row in np.asarray(base, np.float64)])
    sums_o = np.stack([np.bincount(inv, weights=row, minlength=c) for row in np.asarray(other, np.float64)])
    gaps = np.empty(draws)
    for k in range(draws):
        sb = rng.integers(len(sums_b), size=len(sums_b))
        so = rng.integers(len(sums_o), size=len(sums_o))
        w = np.bincount(rng.integers(c, size=c), minlength=c)
        gaps[k] = w @ (sums_o[so].mean(0) - sums_b[sb].mean(0)) / (w @ counts)
    tail = (1 - level) / 2
    return [float(np.quantile(gaps, tail)), float(np.quantile(gaps, 1 - tail))], gaps


def paired_clusters(base: np.ndarray, other: np.ndarray, cluster: np.ndarray) -> dict:
    """Clusters (paths) won by each agent: the one with more successes over their episodes and the seed pairs.

    ``base`` and ``other`` are ``(S, E)`` successes of the seed pairs (seed 0 against seed 0, ...).
    """
    _, inv = np.unique(cluster, return_inverse=True)
    c = inv.max() + 1
    diff = np.bincount(inv, weights=(np.asarray(other, np.float64) - np.asarray(base, np.float64)).sum(0), minlength=c)
    only_base, only_other = int(np.sum(diff < 0)), int(np.sum(diff > 0))
    return {
        "paths": int(c),
        "only_base": only_base,
        "only_other": only_other,
        "level": int(np.sum(diff == 0)),
        "sign_test_p": sign_test(only_base, only_other),
    }


def _trajectories(data: Path, split: str) -> tuple[list, dict[int, int]]:
    """The split's episodes and each episode's path id (one-line errors name the flags)."""
    try:
        episodes = read_split(data, split)[0]
    except DatasetFormatError as e:
        raise SystemExit(f"{e} (--data {data} --split {split})") from None
    return episodes, {e.episode_id: e.trajectory_id for e in episodes}


def compare(cfg: Compare) -> dict:
    """The comparison document (see the module docstring)."""
    episodes, trajectory_of = _trajectories(cfg.data, cfg.split)
    results = load_results(cfg.folder)
    base, other = _by_seed(results, cfg.base, cfg.split, cfg.folder), _by_seed(results, cfg.other, cfg.split, cfg.folder)
    brows, orows = {s: _rows(d) for s, d in base.items()}, {s: _rows(d) for s, d in other.items()}
    ids = sorted(set.intersection(*(set(r) for r in [*brows.values(), *orows.values()])))
    if cfg.skip_first:
        kept = {e.episode_id for e in episodes[cfg.skip_first :]}
        ids = [e for e in ids if e in kept]
    if not ids:
        after = f" after the split's first {cfg.skip_first}" if cfg.skip_first else ""
        raise SystemExit(f"{cfg.folder}: {cfg.base!r} and {cfg.other!r} share no episodes on {cfg.split}{after}")
    unknown = [e for e in ids if e not in trajectory_of]
    if unknown:
        raise SystemExit(f"{split_path(cfg.data, cfg.split)}: episode {unknown[0]} of the eval files is not in this split")

    def per_seed(rows_by_seed, key):  # (S, E)
        return np.array([[rows[e][key] for e in ids] for _, rows in sorted(rows_by_seed.items())], np.float64)

    metrics = (("SR", "success"), ("SPL", "spl"))
    gaps = {k: per_seed(orows, m).mean(0) - per_seed(brows, m).mean(0) for k, m in metrics}
    scene_of = {e.episode_id: e.scene_id for e in episodes}
    clusters = {
        "path": np.array([trajectory_of[e] for e in ids]),
        "house": np.unique([scene_of[e] for e in ids], return_inverse=True)[1],
        "episode": np.arange(len(ids)),
    }
    interval, by_episode = {}, {}
    for k, m in metrics:
        b, o = per_seed(brows, m), per_seed(orows, m)
        interval[k] = [100 * x for x in hierarchical_interval(b, o, clusters[cfg.by], cfg.bootstrap)[0]]
        by_episode[k] = [
            100 * x
            for x in hierarchical_interval(b.mean(0, keepdims=True), o.mean(0, keepdims=True), clusters["episode"], cfg.bootstrap)[0]
        ]
    paired = {"both": 0, "only_base": 0, "only_other": 0, "neither": 0}
    for s in sorted(set(base) & set(other)):
        b = np.array([brows[s][e]["success"] > 0 for e in ids])
        o = np.array([orows[s][e]["success"] > 0 for e in ids])
        paired["both"] += int(np.sum(b & o))
        paired["only_base"] += int(np.sum(b & ~o))
        paired["only_other"] += int(np.sum(~b & o))
        paired["neither"] += int(np.sum(~b & ~o))
    paired["seed_pairs"] = len(set(base) & set(other))
    paired["seeds"] = [len(base), len(other)]
    paired["sign_test_p"] = sign_test(paired["only_base"], paired["only_other"])
    pairs = sorted(set(base) & set(other))
    success_b = np.array([[brows[s][e]["success"] > 0 for e in ids] for s in pairs])
    success_o = np.array([[orows[s][e]["success"] > 0 for e in ids] for s in pairs])
    return {
        "kind": "compare",
        "split": cfg.split,
        "episodes": len(ids),
        "skipped_first": cfg.skip_first,
        "base": cfg.base,
        "other": cfg.other,
        "delta_SR": float(100 * gaps["SR"].mean()),
        "delta_SPL": float(100 * gaps["SPL"].mean()),
        "interval_by": f"seeds, then {cfg.by}s",
        "delta_SR_95": interval["SR"],
        "delta_SPL_95": interval["SPL"],
        "delta_SR_95_episodes": by_episode["SR"],
        "delta_SPL_95_episodes": by_episode["SPL"],
        "paired": paired,
        "paired_paths": paired_clusters(success_b, success_o, clusters["path"]),
        "seeds": {
            cfg.base: [_profile(base[s], brows[s], ids, trajectory_of) for s in sorted(base)],
            cfg.other: [_profile(other[s], orows[s], ids, trajectory_of) for s in sorted(other)],
        },
    }


def headings(cfg: Headings) -> dict:
    """The forward baseline's SR at each start heading and over all of them (see the module docstring)."""
    _, trajectory_of = _trajectories(cfg.data, cfg.split)
    docs: dict[int, dict] = {}
    for doc in load_results(cfg.folder):
        conf = doc.get("config") or {}
        if doc["split"] != cfg.split or doc.get("agent") != "forward" or conf.get("level") != "low":
            continue
        turns = int(conf.get("forward_turns", 0))
        if turns in docs:
            raise SystemExit(f"{doc['_path']}: a second {cfg.split} forward eval at {turns} turns (the first: {docs[turns]['_path']})")
        docs[turns] = doc
    if not docs:
        raise SystemExit(f"{cfg.folder}: no low-level forward eval of {cfg.split} (tinav.eval --agent forward --level low)")
    ids = sorted(set.intersection(*(set(_rows(d)) for d in docs.values())))
    unknown = [e for e in ids if e not in trajectory_of]
    if unknown:
        raise SystemExit(f"{split_path(cfg.data, cfg.split)}: episode {unknown[0]} of the eval files is not in this split")
    turns = sorted(docs)
    success = np.array([[_rows(docs[k])[e]["success"] for e in ids] for k in turns], dtype=float)  # (K, E)
    paths = sorted({trajectory_of[e] for e in ids})
    column = {t: i for i, t in enumerate(paths)}
    path_of = np.array([column[trajectory_of[e]] for e in ids])
    per_path = np.bincount(path_of, success.mean(0), len(paths)) / np.bincount(path_of, minlength=len(paths))
    rng = np.random.default_rng(0)
    draws = per_path[rng.integers(0, len(paths), size=(cfg.bootstrap, len(paths)))].mean(1)
    return {
        "kind": "headings",
        "split": cfg.split,
        "episodes": len(ids),
        "paths": len(paths),
        "turns": turns,
        "degrees": [15 * k for k in turns],
        "SR_by_heading": [float(x) for x in success.mean(1)],
        "SR": float(success.mean()),
        "SR_95": [float(np.quantile(draws, q)) for q in (0.025, 0.975)],
        "SR_range": [float(success.mean(1).min()), float(success.mean(1).max())],
        "paths_reached_at_some_heading": float(np.mean(np.bincount(path_of, success.max(0), len(paths)) > 0)),
        "files": [docs[k]["_path"] for k in turns],
    }


class _Recorder:
    """Wraps a waypoint agent's PolicyActor; keeps the word attention, and the ERG and object attention, of every real decision."""

    def __init__(self, actor, keep_nodes: int = 512):
        self.actor, self.pending = actor, []
        self.decisions: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.words: list[np.ndarray] = []
        self.nodes: list[np.ndarray] = []  # the first ``keep_nodes`` decisions' ERG node matrices (U, D)
        self.keep_nodes = keep_nodes

    def act(self, env, obs, info, fresh):
        actions = self.actor.act(env, obs, info, fresh)
        last = self.actor.last
        ids = np.asarray(info["episode_id"])
        words = last["attention"]["text"].detach().cpu().numpy()
        self.pending = [(None, words[i]) for i in range(len(ids))]
        if "erg" in last:
            text = last["attention"]["objects_text"].detach().cpu().numpy()
            erg = last["erg"]
            self.pending = [((int(ids[i]), erg["nodes"][i].copy(), text[i], erg["beta"][i]), words[i]) for i in range(len(ids))]
        return actions

    def idle(self, actions, rows):
        skip = set(int(r) for r in rows)
        for i, (objects, words) in enumerate(self.pending):
            if i not in skip:
                self.words.append(words)
                if objects is not None:
                    eid, nodes, a_text, a_h = objects
                    if len(self.nodes) < self.keep_nodes:
                        self.nodes.append(nodes)
                    self.decisions.append((eid, nodes[:, 2].copy(), a_text, a_h))  # not a view that keeps the whole matrix
        return self.actor.idle(actions, rows)


def word_selectivity(weights) -> dict:
    """Entropy over ``log L`` and peak (largest weight × ``L``) of attention rows over the words, averaged.

    Each row is one decision's weights over the padded instruction; the padding (weight 0) is not a word.
    Rows over a single word say nothing about selectivity and are skipped.
    """
    entropy, peak = [], []
    for row in weights:
        p = np.asarray(row, np.float64)
        p = p[p > 0]
        if len(p) < 2:
            continue
        entropy.append(float(-(p * np.log(p)).sum() / np.log(len(p))))
        peak.append(float(p.max() * len(p)))
    return {
        "word_decisions": len(entropy),
        "word_entropy": float(np.mean(entropy)) if entropy else float("nan"),
        "word_peak": float(np.mean(peak)) if peak else float("nan"),
    }


def attention_shares(decisions, instruction_of: dict[int, str], names) -> dict:
    """Attention on the named categories among the detected ones, against uniform attention over the detected.

    ``decisions`` holds ``(episode_id, confidence (U,), text-keyed attention (U,), h-keyed attention (U,))``.
    The named shares count only decisions where at least one detected category is named by the instruction.
    Also: the text-keyed attention's mass on the detected categories against their share of the ``U``
    categories, and its entropy over ``log U`` (1: uniform).
    """
    mentioned = {e: mentioned_categories(t, names) for e, t in instruction_of.items()}
    share = {"text": [], "h": []}
    uniform, detected_mass, detected_share, entropy, spread, top = [], [], [], [], [], {}
    for eid, conf, a_text, a_h in decisions:
        det = np.flatnonzero(conf > 0)
        if len(det) == 0:
            continue
        top_u = names[int(np.argmax(a_text))]
        top[top_u] = top.get(top_u, 0) + 1
        detected_mass.append(float(a_text[det].sum()))
        detected_share.append(len(det) / len(conf))
        p = np.clip(a_text, 1e-12, None)
        entropy.append(float(-(p * np.log(p)).sum() / np.log(len(p))))
        spread.append(float(np.log(p).std()))  # log softmax = the scores less a constant: this is the scores' spread
        named = [u for u in det if u in mentioned[eid]]
        if not named:
            continue
        for key, a in (("text", a_text), ("h", a_h)):
            share[key].append(float(a[named].sum() / max(a[det].sum(), 1e-12)))
        uniform.append(len(named) / len(det))
    return {
        "decisions": len(decisions),
        "decisions_with_a_named_detected_category": len(uniform),
        "named_share_text_keyed": float(np.mean(share["text"])) if uniform else float("nan"),
        "named_share_h_keyed": float(np.mean(share["h"])) if uniform else float("nan"),
        "named_share_if_uniform": float(np.mean(uniform)) if uniform else float("nan"),
        "selectivity_text_keyed": float(np.mean(share["text"]) / np.mean(uniform)) if uniform else float("nan"),
        "selectivity_h_keyed": float(np.mean(share["h"]) / np.mean(uniform)) if uniform else float("nan"),
        "mass_on_detected_text_keyed": float(np.mean(detected_mass)) if detected_mass else float("nan"),
        "detected_share_of_categories": float(np.mean(detected_share)) if detected_share else float("nan"),
        "entropy_text_keyed": float(np.mean(entropy)) if entropy else float("nan"),
        "score_std_text_keyed": float(np.mean(spread)) if spread else float("nan"),
        "most_attended": sorted(top.items(), key=lambda kv: -kv[1])[:10],
    }


def object_scale(agent, nodes: list[np.ndarray]) -> dict:
    """How large the ERG's ``O`` and the text-keyed attention's keys are, on recorded node matrices.

    A softmax over the ``U`` categories is only as selective as its scores spread, and the scores are
    the query times the keys ``k(O_u)``: small rows of ``O`` give level scores unless the projections
    grow to make up for them. Reported: the mean norm of the rows of ``O`` of the detected and of the
    undetected categories, of the keys of the detected ones, and of the label embeddings ``D_lab``; and
    how far the GCN's learned adjacency ``E`` moved from its initialisation (the identity plus noise of
    standard deviation 0.01): the mean of its diagonal and the standard deviation off it. An ``E`` near
    the identity passes almost no message between categories.
    """
    if not nodes:
        return {}
    x = torch.from_numpy(np.stack(nodes)).float().to(agent.device)
    with torch.no_grad():
        o = agent.erg(x)["O"]
        keys = agent.policy.attn_o.k(o)
    det = x[..., 2] > 0
    norm, key_norm = o.norm(dim=-1), keys.norm(dim=-1)
    e = agent.erg.gcn.adjacency.detach()
    off = e[~torch.eye(len(e), dtype=torch.bool, device=e.device)]
    return {
        "scale_decisions": len(nodes),
        "o_norm_detected": float(norm[det].mean()) if det.any() else float("nan"),
        "o_norm_undetected": float(norm[~det].mean()) if (~det).any() else float("nan"),
        "key_norm_detected": float(key_norm[det].mean()) if det.any() else float("nan"),
        "label_embedding_norm": float(agent.erg.labels.norm(dim=-1).mean()),
        "adjacency_diagonal_mean": float(e.diagonal().mean()),
        "adjacency_off_diagonal_std": float(off.std()),
    }


def attention(cfg: Attention) -> dict:
    """Play the episodes with the checkpoint and measure its word (and object) attention."""
    cli.check_flags(cfg)
    agent, acfg, episodes, make_env = waypoint_session(cfg.checkpoint, cfg.data, cfg.split, cfg.threads, "attention", need_erg=False)
    episodes = episodes[: cfg.episodes]
    actor = _Recorder(PolicyActor(agent, text_features(MiniLM(), episodes, True)))
    env = make_env(min(cfg.num_envs, len(episodes)))
    rows = rollout(env, [e.episode_id for e in episodes], actor, progress=True, desc="attention")
    doc = attention_shares(actor.decisions, {e.episode_id: e.instruction_text for e in episodes}, list(CATEGORY_NAMES))
    return {
        "kind": "attention",
        "name": cfg.name or cfg.checkpoint.parent.name,
        "model": acfg.model,
        "checkpoint": str(cfg.checkpoint),
        "split": cfg.split,
        "episodes": len(episodes),
        "SR": float(np.mean([r["success"] for r in rows])),
        **word_selectivity(actor.words),
        **doc,
        **object_scale(agent, actor.nodes),
    }


def _emit(doc: dict, out: Path | None) -> dict:

    text = strict_json(doc, indent=1) + "\n"
    if out is not None:
        atomic_write(out, text)
    print(text, end="")
    return doc


def main(cmd: Compare | Attention | Curves | Headings | Readme | Grounding):
    """Run one subcommand (its flags and output file are checked first)."""
    cli.check_flags(cmd)
    if getattr(cmd, "out", None) is not None:
        cli.check_output_file(cmd.out, "--out")
    if isinstance(cmd, Compare):
        return _emit(compare(cmd), cmd.out)
    if isinstance(cmd, Attention):
        return _emit(attention(cmd), cmd.out)
    if isinstance(cmd, Headings):
        return _emit(headings(cmd), cmd.out)
    if isinstance(cmd, Grounding):
        return _emit(grounding(cmd), cmd.out)
    if isinstance(cmd, Curves):
        if cmd.readme is not None:
            cli.check_input_file(cmd.readme, "--readme")
        doc = curves(cmd.logs)
        if cmd.readme is not None:
            logs = " ".join(str(p) for p in cmd.logs)
            replace_section(
                cmd.readme, "curves", f"`python -m tinav.analysis curves {logs} --readme {cmd.readme}`:\n\n{render_curves(doc)}"
            )
        return _emit(doc, cmd.out)

    text = render(cmd.folder, cmd.files)
    flags = "" if cmd.section == "analysis" else f" --section {cmd.section}"
    if cmd.files:
        flags += " --files" + "".join(f" '{g}'" for g in cmd.files)
    replace_section(cmd.readme, cmd.section, f"`python -m tinav.analysis readme {cmd.folder} --readme {cmd.readme}{flags}`:\n\n{text}")
    print(text)
    return text


if __name__ == "__main__":
    cli.run(
        main,
        {"compare": Compare, "attention": Attention, "curves": Curves, "headings": Headings, "readme": Readme, "grounding": Grounding},
        description="Why two agents differ: paired episode comparison, and how selective their word and object attention is.",
    )
