"""How close are a low-level checkpoint's greedy choices? Its action probabilities along its own episodes and a second's.

``python scripts/diagnostics/action_margin_probe.py MAIN SHADOW DATA OUT.json [EPISODES]``: MAIN is evaluated greedily as
``tinav.eval`` does on the first EPISODES (default 30) val_unseen episodes; at every step SHADOW (another checkpoint
of the same model) scores the same observations, its memory fed MAIN's executed actions, so the two are compared on
the same states. OUT gives, for each, the share of each action chosen, the mean probabilities, the mean top
probability, the share of steps whose top two probabilities are within 0.1 (a choice that a small change of weights
flips), how often SHADOW's choice differs from MAIN's, and how often each agrees with the model's oracle on those
states (with the oracle's own action shares there, and those of habitat-sim's greedy follower rule,
:func:`habitat_rule`, as a check that the oracle is not the odd one). Rows with no episode left to play are not counted.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

import tinav.eval
from tinav.actions import FORWARD_STEP, MOVE_FORWARD, NUM_ACTIONS, STOP, TURN_ANGLE, TURN_LEFT, TURN_RIGHT
from tinav.agent import actors
from tinav.eval import EvalConfig
from tinav.io import atomic_write
from tinav.nav.geodesic import distance_field, segments_free
from tinav.scene.scene import AGENT_RADIUS

CLOSE = 0.1
"""Top-two probabilities within this are a close choice."""


def habitat_rule(view, row: int, goal_radius: float = 0.5) -> int:
    """habitat-sim's GreedyGeodesicFollower rule at ``row``'s pose, as a second labeller of the same states.

    Of the primitives ``[turn] * n + [forward]`` (``|n| <= 12``), the one of the highest reward
    ``(geodesic progress of its forward step) / step - 0.0125 (|n| + 1) - 0.25 (blocked)`` gives the
    action (``esp/nav/GreedyFollower.cpp``, ``computeReward``; its near-obstacle term is left out).
    """
    ep = view.episode[row]
    scene, pos, heading = view.scene[row], np.asarray(view.position[row], np.float64), float(view.heading[row])
    field = distance_field(scene, ep.goal_position, AGENT_RADIUS)
    d0 = float(field.distance(pos))
    if d0 < goal_radius:
        return STOP
    turns = np.arange(-12, 13)
    headings = heading + turns * TURN_ANGLE
    xz = pos[[0, 2]]
    ends = np.stack([xz[0] - FORWARD_STEP * np.sin(headings), xz[1] - FORWARD_STEP * np.cos(headings)], axis=1)
    free = segments_free(scene.navigability(AGENT_RADIUS), xz, ends)
    reward = (d0 - field.distance_xz(ends)) / FORWARD_STEP - 0.0125 * (np.abs(turns) + 1) - 0.25 * ~free
    n = int(turns[np.argmax(np.where(np.isfinite(reward), reward, -np.inf))])
    return MOVE_FORWARD if n == 0 else TURN_LEFT if n > 0 else TURN_RIGHT


def _summary(probs: list[np.ndarray]) -> dict:
    p = np.concatenate(probs)
    top2 = np.sort(p, axis=1)[:, -2:]
    choice = p.argmax(1)
    return {
        "steps": len(p),
        "chosen_share": (np.bincount(choice, minlength=NUM_ACTIONS) / len(p)).round(3).tolist(),
        "mean_probability": p.astype(np.float64).mean(0).round(3).tolist(),
        "mean_top_probability": round(float(top2[:, 1].mean()), 3),
        "close_choice_share": round(float(np.mean(top2[:, 1] - top2[:, 0] < CLOSE)), 3),
    }


def main(main_ckpt: Path, shadow_ckpt: Path, data: Path, out: Path, episodes: int = 30) -> None:
    shadow_agent, _ = tinav.eval.load_agent(shadow_ckpt)
    mine: list[np.ndarray] = []
    theirs: list[np.ndarray] = []
    live: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    habitat: list[np.ndarray] = []
    shadow = {"roll": None}

    def act(self, env, obs, info, fresh):
        if self.roll is None:
            self.roll = self.agent.rollout(len(fresh), self.text_feats)
            shadow["roll"] = shadow_agent.rollout(len(fresh), self.text_feats)
        view = env.privileged()
        with torch.no_grad():
            decision = self.roll.decide(view, obs, info, fresh)
            other = shadow["roll"].decide(view, obs, info, fresh)
        mine.append(torch.softmax(decision.logits, -1).numpy())
        theirs.append(torch.softmax(other.logits, -1).numpy())
        live.append(np.ones(len(fresh), bool))
        labels.append(shadow["roll"].oracle(view, np.arange(len(fresh)), fresh))
        goal = [view.episode[r] is not None and view.episode[r].goal_position is not None for r in range(len(fresh))]
        habitat.append(np.array([habitat_rule(view, r) if g else STOP for r, g in enumerate(goal)]))
        choice = decision.logits.argmax(-1).numpy()
        shadow["roll"].act(choice)
        self.last = {}
        return self.roll.act(choice)

    def idle(self, actions, rows):  # rows with no episode left to play: not counted
        live[-1][rows] = False
        return self.roll.idle(actions, rows)

    actors.PolicyActor.act, actors.PolicyActor.idle = act, idle
    with tempfile.TemporaryDirectory() as tmp:  # the eval's own JSON is not kept: its metrics go into OUT
        metrics = tinav.eval.main(EvalConfig(data, Path(tmp) / "eval.json", checkpoint=main_ckpt, episodes=episodes, threads=1))
    mine = [p[m] for p, m in zip(mine, live, strict=True)]
    theirs = [p[m] for p, m in zip(theirs, live, strict=True)]
    label = np.concatenate([o[m] for o, m in zip(labels, live, strict=True)])
    rule = np.concatenate([o[m] for o, m in zip(habitat, live, strict=True)])
    a, b = np.concatenate(mine), np.concatenate(theirs)
    turns = label >= TURN_LEFT
    result = {
        "main": str(main_ckpt),
        "shadow": str(shadow_ckpt),
        "episodes": episodes,
        "main_metrics": {k: round(float(metrics["metrics"][k]), 3) for k in ("TL", "NE", "OSR", "SR", "SPL")},
        "main_on_its_episodes": _summary(mine),
        "shadow_on_main_episodes": _summary(theirs),
        "disagreement": round(float(np.mean(a.argmax(1) != b.argmax(1))), 3),
        "oracle_share": (np.bincount(label, minlength=NUM_ACTIONS) / len(label)).round(3).tolist(),
        "main_oracle_agreement": round(float(np.mean(a.argmax(1) == label)), 3),
        "shadow_oracle_agreement": round(float(np.mean(b.argmax(1) == label)), 3),
        "habitat_rule_share": (np.bincount(rule, minlength=NUM_ACTIONS) / len(rule)).round(3).tolist(),
        "habitat_rule_forward_where_the_oracle_turns": round(float(np.mean(rule[turns] == MOVE_FORWARD)), 3) if turns.any() else None,
    }
    atomic_write(out, json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    if len(sys.argv) not in (5, 6):
        raise SystemExit("usage: python scripts/diagnostics/action_margin_probe.py MAIN SHADOW DATA OUT.json [EPISODES]")
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4]), *map(int, sys.argv[5:]))
