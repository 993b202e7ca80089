"""Waypoint Models' WPN: the discretisation round-trips within half a bin; shapes, masks and the history's reset."""

from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st

from tinav.agent.wpn import DISTANCES, NUM_PANO, OFFSET_LIMIT, PANO_ANGLE, WaypointPredictionNet, from_bins, to_bins


@given(st.floats(-math.pi, math.pi), st.floats(0.0, 3.0))
def test_a_waypoint_to_its_bins_and_back_is_within_half_a_bin(heading, distance):
    view, k, offset = to_bins(np.array([heading]), np.array([distance]))
    assert 0 <= view[0] < NUM_PANO and 0 <= k[0] < len(DISTANCES) and abs(offset[0]) <= OFFSET_LIMIT + 1e-12
    h, d = from_bins(view, k, np.zeros(1))  # the bin alone: within half a view (15°) and half a distance bin
    assert abs(math.remainder(h[0] - heading, 2 * math.pi)) <= PANO_ANGLE / 2 + 1e-9
    assert abs(d[0] - distance) <= 0.25 + 1e-9
    h, _ = from_bins(view, k, offset)  # with the continuous offset: the heading itself
    assert abs(math.remainder(h[0] - heading, 2 * math.pi)) < 1e-9


def test_bins_by_hand():
    view, k, offset = to_bins(np.array([0.0, math.radians(44.0), -math.radians(30.0), math.pi]), np.array([0.1, 1.1, 2.6, 9.0]))
    # 44° is view 1 (30°) plus 14°; -30° is view 11; 180° view 6. 0.1 m is the first bin (0.25 m), 1.1 m the
    # third (1.25 m); 2.6 m and 9 m the last (2.75 m).
    assert view.tolist() == [0, 1, 11, 6] and k.tolist() == [0, 2, 5, 5]
    assert np.allclose(np.degrees(offset), [0.0, 14.0, 0.0, 0.0])
    assert np.allclose(from_bins(view, k, offset)[1], [0.25, 1.25, 2.75, 2.75])


def _inputs(b=3, m=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    text, mask = torch.randn(b, m, 256, generator=g), torch.ones(b, m, dtype=torch.bool)
    mask[0, 4:] = False
    rgb, depth = torch.randn(b, 12, 4, 128, generator=g), torch.randn(b, 12, 4, 128, generator=g)
    return text, mask, rgb, depth, torch.randn(b, 4, generator=g), torch.tensor([-1, 3, 7])


def test_shapes_and_masks():
    torch.manual_seed(0)
    net = WaypointPredictionNet()
    text, mask, rgb, depth, prev_wp, prev_view = _inputs()
    out, state, attn = net(text, mask, rgb, depth, prev_wp, prev_view, net.initial_state(3), torch.ones(3))
    assert out["choice"].shape == (3, 13) and out["distance"].shape == (3, 12, 6) and out["offset"].shape == (3, 12)
    assert (out["offset"].abs() <= OFFSET_LIMIT).all() and state.shape == (3, 2, 256)
    assert attn["pano"].shape == (3, 12) and (attn["text"][0, 4:] == 0).all()


def test_an_episode_start_forgets_the_previous_waypoint_and_view():
    torch.manual_seed(0)
    net = WaypointPredictionNet()
    text, mask, rgb, depth, prev_wp, prev_view = _inputs()
    s = torch.randn(3, 2, 256)
    start = net(text, mask, rgb, depth, prev_wp, prev_view, s, torch.zeros(3))[0]["choice"]
    blank = net(text, mask, rgb, depth, torch.zeros(3, 4), torch.full((3,), -1), net.initial_state(3), torch.ones(3))[0]["choice"]
    torch.testing.assert_close(start, blank)
    going = net(text, mask, rgb, depth, prev_wp, prev_view, s, torch.ones(3))[0]["choice"]
    assert not torch.allclose(going[1:], blank[1:], atol=1e-4)


def test_the_oracle_s_waypoints_executed_reach_the_goal(tiny_dataset, predictor, rgb):
    """The WPN oracle's choice, distance bin and offset, executed in the waypoint env, end within the success radius."""
    from tinav.agent.agents import AgentConfig
    from tinav.agent.checkpoint import load_predictor
    from tinav.agent.pretrain_rgb import load_rgb_encoder
    from tinav.agent.registry import model_spec
    from tinav.agent.text import MiniLM
    from tinav.data.episodes import read_split

    spec = model_spec("waypoint-models")
    torch.manual_seed(0)
    agent = spec.build(AgentConfig(model="waypoint-models"), load_predictor(predictor)[0])
    load_rgb_encoder(agent, rgb, "cpu")
    eps = read_split(tiny_dataset, "train")[0][:6]
    minilm = MiniLM()
    feats = dict(zip([e.episode_id for e in eps], minilm.tokens_of_ids([minilm.token_ids(e.instruction_text) for e in eps])))
    env = spec.make_env(tiny_dataset, "train", 2, 64, 1)
    roll = agent.rollout(2, feats)
    obs, info = env.reset(seed=0, options={"episode_queue": [e.episode_id for e in eps]})
    fresh, pending, done = np.ones(2, bool), np.zeros(2, bool), []
    while len(done) < len(eps):
        queued = env.from_queue.copy()
        with torch.no_grad():
            roll.decide(env.privileged(), obs, info, fresh)
        target = roll.oracle(env.privileged(), np.arange(2), fresh)
        _, k, offset = roll.target
        act = roll.act(target)  # the oracle's own view: its distance bin and offset move the agent
        go = target != 12
        assert np.allclose(act["distance"][go], DISTANCES[k[go]]) and (np.abs(offset) <= OFFSET_LIMIT + 1e-9).all()
        act = roll.idle(act, np.flatnonzero(~queued | pending))
        obs, _, term, trunc, info = env.step(act)
        ended = term | trunc
        done += [float(info["success"][i]) for i in np.flatnonzero(ended & queued & ~pending)]
        fresh, pending = pending, ended
    assert np.mean(done) >= 0.8, done
