"""Does a low-level checkpoint lean on its previous-action input? Evaluate it with that input held at "none".

``python scripts/diagnostics/prev_action_probe.py CKPT DATA OUT.json NAME [EPISODES]``: the checkpoint's policy sees index 0
(an episode's first step: no previous action) at every step, and is evaluated as ``tinav.eval`` does on the first
EPISODES (default 100) val_unseen episodes. A policy that turns in place because it just turned (a copycat
shortcut) stops doing so here; one that turns for what it sees does not.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

import tinav.eval
from tinav.eval import EvalConfig


def _without_previous_action(load):
    def load_agent(path):
        agent, acfg = load(path)
        emb = agent.policy.action
        emb.forward = lambda index: torch.nn.functional.embedding(torch.zeros_like(index), emb.weight)
        return agent, acfg

    return load_agent


def main(ckpt: Path, data: Path, out: Path, name: str, episodes: int = 100) -> None:
    tinav.eval.load_agent = _without_previous_action(tinav.eval.load_agent)
    tinav.eval.main(EvalConfig(data, out, checkpoint=ckpt, episodes=episodes, name=name, threads=1))


if __name__ == "__main__":
    if len(sys.argv) not in (5, 6):
        raise SystemExit("usage: python scripts/diagnostics/prev_action_probe.py CKPT DATA OUT.json NAME [EPISODES]")
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4], *map(int, sys.argv[5:]))
