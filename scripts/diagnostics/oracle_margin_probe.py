"""Where a waypoint agent and its teacher part: how close the teacher's candidates are, and what a disagreement costs.

``python scripts/diagnostics/oracle_margin_probe.py CHECKPOINT DATA OUT.json [EPISODES] [SPLIT]``: the ``bg-cma`` or ``graph-cma``
CHECKPOINT plays the first EPISODES (default 200) episodes of SPLIT (default ``train``: the houses it was taught on)
greedily, as ``tinav.eval`` does. At every decision, before it moves, each candidate's end point (the straight move cut
by the collision kernel, as the oracle sees it) gets its geodesic distance to the goal, and BG-CMA's oracle
(:func:`tinav.agent.oracles.waypoint_oracle`) labels the decision. OUT gives:

- ``agreement``: the share of decisions whose choice is the oracle's (training logs the same on the oracle's and
  the policy's own states, under schedule sampling);
- the oracle's margin: over its candidate decisions, the gap from its candidate's goal distance to the next best
  one's; the shares within 0.25, 0.5 and 1 m say how often its pick is a near tie that no observation can settle;
- the cost of a disagreement: when the agent picks another candidate, how much further from the goal that one ends
  (its regret; within 0.5 m is a near tie), and the STOP confusions (the agent stops where the oracle moves, and
  moves where the oracle stops), with the goal distance at those decisions.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from tinav.agent import actors
from tinav.agent.agents import text_features
from tinav.agent.checkpoint import load_agent
from tinav.agent.oracles import ORACLE_STOP_DISTANCE, candidate_goal_distances, waypoint_oracle
from tinav.agent.text import MiniLM
from tinav.data import read_split
from tinav.envs import make_vec
from tinav.io import atomic_write, strict_json
from tinav.runtime import init_taichi


def probe(checkpoint: Path, data: Path, split: str, episodes: int, num_envs: int = 8) -> dict:
    torch.set_num_threads(init_taichi(1))
    agent, acfg = load_agent(checkpoint)
    eps = read_split(data, split)[0][:episodes]
    actor = actors.PolicyActor(agent, text_features(MiniLM(), eps, False))
    n = min(num_envs, len(eps))
    env = make_vec(agent.spec.env_id, n, data=data, split=split, width=acfg.view_size, height=acfg.view_size, semantic=agent.spec.semantic)
    ids = [e.episode_id for e in eps]
    obs, info = env.reset(seed=0, options={"episode_queue": list(ids)})
    fresh, pending = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    done, records = set(), []
    while len(done) < len(ids):
        queued = env.from_queue.copy()
        now = np.asarray(info["episode_id"]).copy()
        actions = actor.act(env, obs, info, fresh)
        live = np.flatnonzero(queued & ~pending)
        cands, choice = actor.last["candidates"], np.asarray(actor.last["choice"]).reshape(-1)
        rows = np.arange(n)
        view = env.privileged()
        dist = candidate_goal_distances(view, rows, cands)
        label = waypoint_oracle(view, rows, cands)
        k = cands.mask.shape[1]
        for i in live:
            records.append((int(label[i]), int(choice[i]), dist[i].copy(), float(view.distance[i]), k))
        actions = actor.idle(actions, np.flatnonzero(~queued | pending))
        obs, _, term, trunc, info = env.step(actions)
        ended = term | trunc
        done.update(int(now[i]) for i in np.flatnonzero(ended & queued))
        fresh, pending = pending, ended
    env.close()
    return summarise(records, checkpoint, split, len(ids))


def _shares(x: np.ndarray, bounds=(0.25, 0.5, 1.0)) -> dict:
    return {f"within_{b}_m": float(np.mean(x <= b)) if len(x) else None for b in bounds}


def summarise(records, checkpoint: Path, split: str, episodes: int) -> dict:
    if not records:
        raise SystemExit(f"{checkpoint}: no decisions were played on {split}")
    label = np.array([r[0] for r in records])
    choice = np.array([r[1] for r in records])
    k = records[0][4]
    goal = np.array([r[3] for r in records])
    move = label < k
    margins, regrets = [], []
    for lab, ch, d, _, _ in records:
        if lab < k:
            finite = np.sort(d[np.isfinite(d)])
            if len(finite) >= 2:
                margins.append(finite[1] - finite[0])
            if ch < k and ch != lab:
                regrets.append(d[ch] - d[lab])
    margins, regrets = np.array(margins), np.array(regrets)
    stop_early = move & (choice == k)
    stop_missed = ~move & (choice < k)
    return {
        "checkpoint": str(checkpoint),
        "split": split,
        "episodes": episodes,
        "decisions": len(records),
        "agreement": float(np.mean(label == choice)),
        "oracle_stop_share": float(np.mean(~move)),
        "oracle_margin": {"decisions": len(margins), "median_m": float(np.median(margins)), **_shares(margins)},
        "disagreements_between_candidates": {
            "share_of_decisions": float(len(regrets) / len(records)),
            "median_regret_m": float(np.median(regrets)) if len(regrets) else None,
            **_shares(regrets),
        },
        "agent_stops_where_oracle_moves": {
            "share_of_decisions": float(np.mean(stop_early)),
            "median_goal_distance_m": float(np.median(goal[stop_early])) if stop_early.any() else None,
        },
        "agent_moves_where_oracle_stops": {
            "share_of_decisions": float(np.mean(stop_missed)),
            "oracle_stop_distance_m": ORACLE_STOP_DISTANCE,
        },
    }


if __name__ == "__main__":
    if len(sys.argv) not in (4, 5, 6):
        raise SystemExit(__doc__.splitlines()[2])
    ckpt, data, out = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    if not ckpt.is_file() or not data.is_dir():
        raise SystemExit(f"{ckpt if not ckpt.is_file() else data}: no such {'checkpoint' if not ckpt.is_file() else 'dataset folder'}")
    if len(sys.argv) > 4 and not (sys.argv[4].isdigit() and int(sys.argv[4]) > 0):
        raise SystemExit(f"EPISODES {sys.argv[4]!r}: expected a positive whole number")
    n = int(sys.argv[4]) if len(sys.argv) > 4 else 200
    split = sys.argv[5] if len(sys.argv) > 5 else "train"
    doc = probe(ckpt, data, split, n)
    atomic_write(out, strict_json(doc, indent=1) + "\n")
    print(json.dumps(doc, indent=1))
