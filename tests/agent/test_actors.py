"""The vectorised rollout: a split's rows do not depend on how many episodes run at a time (issue 43, bug 5)."""

import pytest

from tinav.eval import EvalConfig, evaluate


@pytest.mark.parametrize("agent", ["replay", "bg-cma-r2r"])  # low level, and a shipped waypoint agent
def test_per_episode_rows_are_the_same_at_1_4_and_32_envs(tiny_dataset, tmp_path, agent):
    # 11 episodes: neither 4 nor 32 envs divide them, so envs go idle while others still run; an idle env's
    # episode must never overwrite the row of the finished episode it was given last.
    rows = {
        n: evaluate(
            EvalConfig(data=tiny_dataset, out=tmp_path / "x.json", agent=agent, split="train", episodes=11, num_envs=n), progress=False
        )["episodes"]
        for n in (1, 4, 32)
    }
    assert [r["episode_id"] for r in rows[1]] == list(range(1, 12))
    assert rows[4] == rows[1] and rows[32] == rows[1]
