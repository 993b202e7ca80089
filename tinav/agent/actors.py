"""Agents that act in a vector env, and the batched rollout that evaluates them on a split.

An actor turns a batch of observations into a batch of env actions and keeps its own per-row
memory (recurrent state, previous action), cleared where ``fresh`` marks a row's first step of an
episode. Two action spaces:

- ``tinav/VLNCE-Waypoint-v0`` (BG-CMA's): :class:`WaypointPolicyActor` (a trained BG-CMA) and
  :class:`WaypointBaseline` (``random``: a random candidate or STOP; ``forward``: the candidate
  most nearly straight ahead while one lies within 45° of it, then STOP; ``expert``: BG-CMA's
  oracle, the upper bound);
- ``tinav/VLNCE-v0`` (VLN-CE's low level): :class:`LowLevelPolicyActor` (a trained CMA) and
  :class:`LowLevelBaseline` (``random``: actions drawn from the train split's reference action
  frequencies, as VLN-CE's random agent; ``forward``: the train split's mean number of forward
  steps, then STOP, as VLN-CE's hand-crafted agent; ``expert``: the shortest-path follower).

:func:`rollout` plays a list of episodes with N rows through the env's episode queue and
returns one metrics row per episode, each counted once.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from tinav.envs.core import MOVE_FORWARD, STOP
from tinav.metrics import METRIC_KEYS


def batch_text(feats: dict[int, np.ndarray], ids) -> tuple[torch.Tensor, torch.Tensor]:
    """Pad the cached token features of episodes ``ids`` into ``(N, M, 384)`` and a mask.

    An episode missing from ``feats`` (a row idling after the queue ran out) gets one zero token.
    """
    arrs = [feats.get(int(i)) for i in ids]
    dim = next((a.shape[1] for a in arrs if a is not None), 384)
    arrs = [a if a is not None else np.zeros((1, dim), np.float32) for a in arrs]
    m = max(len(a) for a in arrs)
    out = np.zeros((len(arrs), m, dim), np.float32)
    mask = np.zeros((len(arrs), m), bool)
    for k, a in enumerate(arrs):
        out[k, : len(a)] = a
        mask[k, : len(a)] = True
    return torch.from_numpy(out), torch.from_numpy(mask)


class WaypointPolicyActor:
    """A trained BG-CMA agent (``tinav.train.Agent``), greedy."""

    def __init__(self, agent, text_feats: dict[int, np.ndarray], max_candidates: int):
        self.agent, self.text_feats, self.k = agent, text_feats, max_candidates
        self.h = self.prev = None
        self.last: dict = {}

    def act(self, env, obs, info, fresh: np.ndarray) -> dict[str, np.ndarray]:
        from tinav.agent.bgcma import propose, to_env_actions

        n = len(fresh)
        if self.h is None:
            self.h, self.prev = torch.zeros(n, self.agent.policy.hidden), torch.zeros(n)
        cands = propose(self.agent.predictor, obs["depth"], self.k)
        text, tmask = batch_text(self.text_feats, info["episode_id"])
        f = torch.from_numpy(fresh)
        self.prev = torch.where(f, torch.zeros(n), self.prev)
        extra = {}
        if hasattr(self.agent, "nodes"):  # Graph-CMA: the ERG of this step's detections
            extra["nodes"] = self.agent.nodes(env.core, np.arange(n), obs, cands)
        with torch.no_grad():
            logits, self.h, attn = self.agent.step(obs, cands, text, tmask, self.prev, self.h, (~f).float(), **extra)
        choice = logits.argmax(-1).numpy()
        k = cands.mask.shape[1]
        self.prev = torch.from_numpy(np.where(choice >= k, 0.0, cands.heading[np.arange(n), np.minimum(choice, k - 1)])).float()
        self.last = {"candidates": cands, "choice": choice, "attention": attn}
        if "objects" in attn:
            from tinav.scene.categories import CATEGORY_NAMES

            self.last["erg"] = {"labels": list(CATEGORY_NAMES), "beta": attn["objects"].cpu().numpy(), "nodes": extra["nodes"]}
        return to_env_actions(cands, choice)

    @staticmethod
    def idle(actions: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
        actions["stop"][rows] = 1
        return actions


class WaypointBaseline:
    """``random``, ``forward`` or ``expert`` over the waypoint predictor's candidates."""

    def __init__(self, kind: str, predictor, max_candidates: int, seed: int = 0):
        self.kind, self.predictor, self.k = kind, predictor, max_candidates
        self.rng = np.random.default_rng(seed)
        self.last: dict = {}

    def act(self, env, obs, info, fresh: np.ndarray) -> dict[str, np.ndarray]:
        from tinav.agent.bgcma import oracle, propose, to_env_actions

        cands = propose(self.predictor, obs["depth"], self.k)
        n, k = cands.mask.shape
        if self.kind == "expert":
            choice = oracle(env.core, np.arange(n), cands)
        else:
            choice = np.full(n, k, dtype=np.int64)
            for i in range(n):
                valid = np.flatnonzero(cands.mask[i])
                if self.kind == "random":
                    choice[i] = int(self.rng.choice(np.append(valid, k)))
                elif len(valid):
                    off = np.abs((cands.heading[i, valid] + math.pi) % (2 * math.pi) - math.pi)
                    if off.min() < math.pi / 4:
                        choice[i] = int(valid[np.argmin(off)])
        self.last = {"candidates": cands, "choice": choice}
        return to_env_actions(cands, choice)

    idle = staticmethod(WaypointPolicyActor.idle)


class LowLevelPolicyActor:
    """A trained low-level CMA agent (``tinav.train.LowLevelAgent``), greedy."""

    def __init__(self, agent, text_feats: dict[int, np.ndarray]):
        self.agent, self.text_feats = agent, text_feats
        self.state = self.prev = self.ids = None
        self.last: dict = {}

    def act(self, env, obs, info, fresh: np.ndarray) -> np.ndarray:
        n = len(fresh)
        if self.state is None:
            self.state, self.prev = self.agent.policy.initial_state(n), torch.zeros(n, dtype=torch.long)
        f = torch.from_numpy(fresh)
        self.prev = torch.where(f, torch.zeros_like(self.prev), self.prev)
        ids = np.array(info["episode_id"])
        with torch.no_grad():
            if self.ids is None or not np.array_equal(self.ids, ids):  # encode each instruction once
                text, self.tmask = batch_text(self.text_feats, ids)
                self.c, self.ids = self.agent.encode(text, self.tmask), ids
            nodes = self.agent.nodes(env.core, np.arange(n), obs) if getattr(self.agent, "with_erg", False) else None
            logits, self.state, attn = self.agent.step(obs, self.c, self.tmask, self.prev, self.state, (~f).float(), nodes)
        act = logits.argmax(-1)
        self.prev = act + 1
        self.last = {"attention": attn}
        return act.numpy()

    @staticmethod
    def idle(actions: np.ndarray, rows: np.ndarray) -> np.ndarray:
        actions[rows] = STOP
        return actions


class LowLevelBaseline:
    """``random``, ``forward`` or ``expert`` with VLN-CE's four actions.

    Args:
        kind: which baseline.
        action_freq: ``(4,)`` action frequencies of the train split's reference actions (``random``).
        forward_steps: forward steps before STOP (``forward``).
        seed: seed of ``random``.
    """

    def __init__(self, kind: str, action_freq: np.ndarray, forward_steps: int, seed: int = 0):
        from tinav.agent.cma import FollowerOracle

        self.kind, self.freq, self.forward_steps = kind, np.asarray(action_freq, float), int(forward_steps)
        self.rng = np.random.default_rng(seed)
        self.oracle = FollowerOracle()
        self.count: np.ndarray | None = None
        self.last: dict = {}

    def act(self, env, obs, info, fresh: np.ndarray) -> np.ndarray:
        n = len(fresh)
        if self.count is None:
            self.count = np.zeros(n, dtype=np.int64)
        self.count[fresh] = 0
        if self.kind == "expert":
            act = self.oracle(env.core, np.arange(n), fresh)
        elif self.kind == "random":
            act = self.rng.choice(4, size=n, p=self.freq / self.freq.sum())
        else:
            act = np.where(self.count < self.forward_steps, MOVE_FORWARD, STOP)
        self.count += 1
        return act

    idle = staticmethod(LowLevelPolicyActor.idle)


def rollout(env, episode_ids: list[int], actor, seed: int = 0, progress: bool = False, desc: str = "eval") -> list[dict]:
    """Play ``episode_ids`` with ``actor`` in the vector ``env``; one metrics row per episode, in the given order."""
    from tqdm import tqdm

    n = env.num_envs
    if len(set(episode_ids)) != len(episode_ids):
        raise ValueError("rollout: episode_ids holds duplicates")
    obs, info = env.reset(seed=seed, options={"episode_queue": list(episode_ids)})
    fresh = np.ones(n, dtype=bool)
    pending = np.zeros(n, dtype=bool)
    done_rows: dict[int, dict] = {}
    steps = np.zeros(n, dtype=np.int64)
    bar = tqdm(total=len(episode_ids), desc=desc, disable=not progress, leave=False)
    while len(done_rows) < len(episode_ids):
        queued = env.from_queue.copy()
        ids = np.asarray(info["episode_id"]).copy()
        actions = actor.act(env, obs, info, fresh)
        actions = actor.idle(actions, np.flatnonzero(~queued | pending))
        obs, _, term, trunc, info = env.step(actions)
        steps += ~pending
        ended = term | trunc
        for i in np.flatnonzero(ended & queued):
            row = {"episode_id": int(ids[i]), "steps": int(steps[i])}
            row.update({m: float(info[m][i]) for m in METRIC_KEYS if m in info})
            done_rows[int(ids[i])] = row
            bar.update(1)
        steps[ended] = 0
        fresh, pending = pending, ended
    bar.close()
    return [done_rows[int(e)] for e in episode_ids]
