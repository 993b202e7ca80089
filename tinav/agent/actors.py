"""Agents that act in a vector env, and the batched rollout that evaluates them on a split.

An actor turns a batch of observations into a batch of env actions and keeps its own per-row
memory (recurrent state, previous action), cleared where ``fresh`` marks a row's first step of an
episode.

- :class:`PolicyActor`: a trained agent of any model, greedy;
- ``tinav/VLNCE-Waypoint-v0`` (BG-CMA's): :class:`WaypointBaseline` (``random``: a random
  candidate or STOP; ``forward``: the candidate most nearly straight ahead while one lies within 45° of it, then STOP; ``expert``: BG-CMA's
  oracle, the upper bound);
- ``tinav/VLNCE-v0`` (VLN-CE's low level): :class:`LowLevelBaseline` (``random``: actions drawn
  from the train split's reference action frequencies, as VLN-CE's random agent; ``forward``: the train split's mean number of forward
  steps, then STOP, as VLN-CE's hand-crafted agent, whose random heading the uniform start headings give, or a fixed
  number of right turns first, to sweep them; ``expert``: the shortest-path follower).

:func:`rollout` plays a list of episodes with N rows through the env's episode queue and
returns one metrics row per episode, each counted once.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tqdm import tqdm

from tinav.actions import MOVE_FORWARD, STOP, TURN_RIGHT, wrap_angles
from tinav.agent.candidates import Camera, propose, to_env_actions
from tinav.agent.oracles import FollowerOracle, waypoint_oracle
from tinav.metrics import METRIC_KEYS


class PolicyActor:
    """A trained agent of any model (``tinav.agent.agents``), greedy: its own decision step, under ``no_grad``.

    ``last`` holds what the demo and the reports show of the last decision (the candidates, the
    choice, the attention and, for Graph-CMA, the ERG).
    """

    def __init__(self, agent, text_feats: dict[int, np.ndarray]):
        self.agent, self.text_feats = agent, text_feats
        self.roll = None
        self.last: dict = {}

    def act(self, env, obs, info, fresh: np.ndarray):
        if self.roll is None:
            self.roll = self.agent.rollout(len(fresh), self.text_feats)
        with torch.no_grad():
            decision = self.roll.decide(env.privileged(), obs, info, fresh)
        choice = decision.logits.argmax(-1).numpy()
        self.last = self.roll.explain(decision, choice)
        return self.roll.act(choice)

    def idle(self, actions, rows: np.ndarray):
        return self.roll.idle(actions, rows)


def _stop_waypoints(actions: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
    actions["stop"][rows] = 1
    return actions


def _stop_low_level(actions: np.ndarray, rows: np.ndarray) -> np.ndarray:
    actions[rows] = STOP
    return actions


class WaypointBaseline:
    """``random``, ``forward`` or ``expert`` over the waypoint predictor's candidates."""

    def __init__(self, kind: str, predictor, max_candidates: int, seed: int = 0):
        self.kind, self.predictor, self.k = kind, predictor, max_candidates
        self.rng = np.random.default_rng(seed)
        self.last: dict = {}

    def act(self, env, obs, info, fresh: np.ndarray) -> dict[str, np.ndarray]:
        view = env.privileged()
        cands = propose(self.predictor, obs["depth"], self.k, Camera.of(view.sensors))
        n, k = cands.mask.shape
        if self.kind == "expert":
            choice = waypoint_oracle(view, np.arange(n), cands)
        else:
            choice = np.full(n, k, dtype=np.int64)
            for i in range(n):
                valid = np.flatnonzero(cands.mask[i])
                if self.kind == "random":
                    choice[i] = int(self.rng.choice(np.append(valid, k)))
                elif len(valid):
                    off = np.abs(wrap_angles(cands.heading[i, valid]))
                    if off.min() < math.pi / 4:
                        choice[i] = int(valid[np.argmin(off)])
        self.last = {"candidates": cands, "choice": choice}
        return to_env_actions(cands, choice)

    idle = staticmethod(_stop_waypoints)


class LowLevelBaseline:
    """``random``, ``forward`` or ``expert`` with VLN-CE's four actions.

    Args:
        kind: which baseline.
        action_freq: ``(4,)`` action frequencies of the train split's reference actions (``random``).
        forward_steps: forward steps before STOP (``forward``).
        seed: seed of ``random``.
        turns: 15-degree right turns before the forward steps (``forward``): VLN-CE's hand-crafted agent draws
            them at random, which on splits whose start headings are uniform, as tinav's are, changes the
            distribution of nothing; a fixed number turns every start, to sweep the headings.
    """

    def __init__(self, kind: str, action_freq: np.ndarray, forward_steps: int, seed: int = 0, turns: int = 0):
        self.kind, self.freq, self.forward_steps = kind, np.asarray(action_freq, float), int(forward_steps)
        self.turns = int(turns)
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
            act = self.oracle(env.privileged(), np.arange(n), fresh)
        elif self.kind == "random":
            act = self.rng.choice(4, size=n, p=self.freq / self.freq.sum())
        else:
            act = np.where(self.count < self.turns, TURN_RIGHT, np.where(self.count < self.turns + self.forward_steps, MOVE_FORWARD, STOP))
        self.count += 1
        return act

    idle = staticmethod(_stop_low_level)


class ReplayActor:
    """The expert's replay: each episode's ground-truth actions (``{split}_gt.json.gz``), then STOP.

    It plays only the episodes that have ground-truth actions (:meth:`playable`), in
    ``tinav/VLNCE-v0`` with the smallest views and no RGB (:attr:`ENV`): the actions need no sensors.
    """

    ENV = {"width": 8, "height": 8, "rgb": False}

    def __init__(self, episodes):
        self.actions = {e.episode_id: list(e.gt_actions or []) for e in episodes}
        self.count: np.ndarray | None = None

    @staticmethod
    def playable(episodes) -> list:
        """The episodes with ground-truth actions."""
        return [e for e in episodes if e.gt_actions is not None]

    def act(self, env, obs, info, fresh: np.ndarray) -> np.ndarray:
        n = len(fresh)
        if self.count is None:
            self.count = np.zeros(n, dtype=np.int64)
        self.count[fresh] = 0
        out = np.full(n, STOP, dtype=np.int64)
        for i, episode_id in enumerate(info["episode_id"]):
            acts = self.actions.get(int(episode_id), [])
            if self.count[i] < len(acts):
                out[i] = acts[self.count[i]]
        self.count += 1
        return out

    idle = staticmethod(_stop_low_level)


def rollout(
    env,
    episode_ids: list[int],
    actor,
    seed: int = 0,
    progress: bool = False,
    desc: str = "eval",
    finished: dict[int, dict] | None = None,
    trace: dict[int, list] | None = None,
) -> list[dict]:
    """Play ``episode_ids`` with ``actor`` in the vector ``env``; one metrics row per episode, in the given order.

    ``finished`` (if given) receives each episode's row as soon as it ends, so a caller still has
    the finished episodes when a later one fails. ``trace`` (if given) receives, per episode id,
    the agent's state at its start and after each of its steps: ``{"position", "heading", "stop"}``,
    as VLN-CE's leaderboard predictions file holds them.
    """
    n = env.num_envs
    if len(set(episode_ids)) != len(episode_ids):
        raise ValueError("rollout: episode_ids holds duplicates")
    obs, info = env.reset(seed=seed, options={"episode_queue": list(episode_ids)})
    if trace is not None:
        for i in np.flatnonzero(env.from_queue):
            trace.setdefault(int(info["episode_id"][i]), []).append(_state(info, i, False))
    fresh = np.ones(n, dtype=bool)
    pending = np.zeros(n, dtype=bool)
    done_rows: dict[int, dict] = {} if finished is None else finished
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
        if trace is not None:
            for i in range(n):
                if pending[i] and env.from_queue[i]:  # this step reset the row: its next episode's first state
                    trace.setdefault(int(info["episode_id"][i]), []).append(_state(info, i, False))
                elif queued[i] and not pending[i]:
                    trace[int(ids[i])].append(_state(info, i, bool(term[i])))
        for i in np.flatnonzero(ended & queued):
            row = {"episode_id": int(ids[i]), "steps": int(steps[i])}
            row.update({m: float(info[m][i]) for m in METRIC_KEYS if m in info})
            done_rows[int(ids[i])] = row
            bar.update(1)
        steps[ended] = 0
        fresh, pending = pending, ended
    bar.close()
    return [done_rows[int(e)] for e in episode_ids]


def _state(info: dict, row: int, stop: bool) -> dict:
    """Row ``row``'s state in a vector env's ``info``, as VLN-CE's predictions file holds it."""
    return {"position": [float(x) for x in info["position"][row]], "heading": float(info["heading"][row]), "stop": stop}
