"""The low-level CMA, its oracle and loss weights, the env's episode queue and batched rollouts."""

import numpy as np
import pytest
import torch

from tinav.agent.actors import LowLevelBaseline, rollout
from tinav.agent.cma import CMAPolicy
from tinav.agent.oracles import INFLECTION_WEIGHT, FollowerOracle, dagger_beta, inflection_weights, schedule_beta
from tinav.agent.policy import Attention, GraphCMA, WaypointCMA, scores_through
from tinav.envs.vlnce import VLNCEVectorEnv
from tinav.scene import NUM_CATEGORIES


def test_inflection_weights_by_hand():
    oracle = np.array([1, 1, 2, 0, 3])
    previous = np.array([1, 2, 2, -1, 1])  # -1: the first step of an episode
    np.testing.assert_array_equal(inflection_weights(oracle, previous), [1.0, INFLECTION_WEIGHT, 1.0, INFLECTION_WEIGHT, INFLECTION_WEIGHT])


def test_bg_cma_schedule_sampling_beta_steps_down_every_five_epochs_from_three_quarters():
    # BG-CMA's schedule: 0.75 ** (epoch // 5 + 1), so the oracle never acts alone, even at epoch 0.
    assert [schedule_beta(e) for e in (0, 4, 5, 9, 10, 19)] == pytest.approx([0.75, 0.75, 0.5625, 0.5625, 0.421875, 0.31640625])


def test_dagger_beta_starts_with_teacher_forcing_and_decays():
    assert dagger_beta(0) == 1.0
    assert dagger_beta(1) == pytest.approx(0.75)
    assert dagger_beta(4) == pytest.approx(0.75**4)


@pytest.mark.parametrize("bias", [False, True])
def test_scores_through_the_projection_equal_the_projected_keys_and_their_gradients(bias):
    torch.manual_seed(0)
    linear = torch.nn.Linear(384, 128, bias=bias).double()
    query = torch.randn(5, 128, dtype=torch.float64, requires_grad=True)
    keys = torch.randn(5, 100, 384, dtype=torch.float64, requires_grad=True)
    fast = scores_through(query, linear, keys)
    # The reference projects every key first, in numpy.
    w, b = linear.weight.detach().numpy(), (linear.bias.detach().numpy() if bias else 0.0)
    ref = np.einsum("bh,bkh->bk", query.detach().numpy(), keys.detach().numpy() @ w.T + b)
    np.testing.assert_allclose(fast.detach().numpy(), ref, rtol=1e-12, atol=1e-12)
    # The gradients of the projected form, by autograd, for every input and parameter.
    slow = torch.einsum("bh,bkh->bk", query, linear(keys))
    upstream = torch.randn_like(fast)
    grads = torch.autograd.grad((fast * upstream).sum(), [query, keys, *linear.parameters()])
    expect = torch.autograd.grad((slow * upstream).sum(), [query, keys, *linear.parameters()])
    for got, want in zip(grads, expect):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


def test_attention_weights_and_pooling_by_numpy():
    torch.manual_seed(1)
    attn = Attention(512, 384).double()
    query, keys = torch.randn(4, 512, dtype=torch.float64), torch.randn(4, 9, 384, dtype=torch.float64)
    mask = torch.ones(4, 9, dtype=torch.bool)
    mask[1, 3:] = False
    pooled, w = attn(query, keys, mask)
    q, k = attn.q.weight.detach().numpy(), attn.k.weight.detach().numpy()
    s = np.einsum("bh,bkh->bk", query.numpy() @ q.T, keys.numpy() @ k.T) / np.sqrt(128)
    s = np.where(mask.numpy(), s, -np.inf)
    e = np.exp(s - s.max(1, keepdims=True))
    ref_w = e / e.sum(1, keepdims=True)
    np.testing.assert_allclose(w.detach().numpy(), ref_w, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(pooled.detach().numpy(), np.einsum("bk,bkd->bd", ref_w, keys.numpy()), rtol=1e-10, atol=1e-12)
    assert (w[1, 3:] == 0).all()


def _inputs(b=3, m=7, p=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    text = torch.randn(b, m, 256, generator=g)
    mask = torch.ones(b, m, dtype=torch.bool)
    mask[0, 5:] = False
    return text, mask, torch.randn(b, p, 128, generator=g), torch.randn(b, p, 128, generator=g), torch.tensor([0, 2, 4])


def test_cma_shapes_state_reset_and_attention():
    torch.manual_seed(0)
    pol = CMAPolicy()
    text, mask, rgb, depth, prev = _inputs()
    state = torch.randn(3, 2, pol.hidden)
    logits, new, attn = pol(text, mask, rgb, depth, prev, state, torch.ones(3))
    assert logits.shape == (3, 4) and new.shape == (3, 2, pol.hidden)
    assert attn["text"].shape == (3, 7) and attn["rgb"].shape == (3, 4) and attn["depth"].shape == (3, 4)
    torch.testing.assert_close(attn["text"].sum(-1), torch.ones(3))
    assert (attn["text"][0, 5:] == 0).all()  # padding gets no attention
    # not_done = 0 is the same as a zero state.
    a, _, _ = pol(text, mask, rgb, depth, prev, state, torch.zeros(3))
    b, _, _ = pol(text, mask, rgb, depth, prev, pol.initial_state(3), torch.ones(3))
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, logits)


# --- every input matters, and each ablate_* flag removes exactly its own ------------------------------------
# The four policies: the low-level CMA with and without the ERG, BG-CMA (WaypointCMA) and Graph-CMA. Each row of a
# batch is compared with the same row after one input was redrawn: un-ablated, every input moves the logits; with an
# ``ablate_*`` flag the logits of its input are bit-identical and every other input still moves them.
FLAGS = {"text": "ablate_instruction", "rgb": "ablate_rgb", "depth": "ablate_depth"}
B, M, K = 3, 7, 4


def _draw(seed: int, objects: bool) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = {
        "text": torch.randn(B, M, 256, generator=g),
        "rgb": torch.randn(B, K, 128, generator=g),
        "depth": torch.randn(B, K, 128, generator=g),
    }
    if objects:
        out["objects"] = torch.relu(torch.randn(B, NUM_CATEGORIES, 384, generator=g))
    return out


def _low_level(erg: bool):
    def make(**flags):
        torch.manual_seed(0)
        return CMAPolicy(object_dim=384 if erg else None, **flags)

    def run(pol, x):
        mask = torch.ones(B, M, dtype=torch.bool)
        logits, _, _ = pol(
            x["text"], mask, x["rgb"], x["depth"], torch.tensor([0, 2, 4]), pol.initial_state(B), torch.ones(B), x.get("objects")
        )
        return logits

    return make, run


def _waypoint(graph: bool):
    def make(**flags):
        torch.manual_seed(0)
        return GraphCMA(object_dim=384, rgb_dim=128, **flags) if graph else WaypointCMA(rgb_dim=128, **flags)

    def run(pol, x):
        cand = pol.candidates(x["rgb"], x["depth"], torch.linspace(-1.0, 1.0, K).expand(B, K))
        args = (x["text"], torch.ones(B, M, dtype=torch.bool), cand, torch.ones(B, K, dtype=torch.bool), torch.zeros(B))
        logits, _, _ = pol(*args, torch.zeros(B, pol.hidden), torch.ones(B), *([x["objects"]] if graph else []))
        return logits

    return make, run


MODELS = {"cma": _low_level(False), "cma+erg": _low_level(True), "bg-cma": _waypoint(False), "graph-cma": _waypoint(True)}


def _changed_rows(run, pol, base: dict, key: str) -> torch.Tensor:
    """Per row, whether redrawing ``key`` changes the logits."""
    other = {**base, key: _draw(1, "objects" in base)[key]}
    with torch.no_grad():
        a, b = run(pol, base), run(pol, other)
    return (a - b).abs().amax(-1) > 1e-5


@pytest.mark.parametrize("model", MODELS)
def test_every_input_changes_the_output(model):
    make, run = MODELS[model]
    pol = make()
    base = _draw(0, model in ("cma+erg", "graph-cma"))
    for key in base:
        assert _changed_rows(run, pol, base, key).all(), f"{model}: {key} does not change the logits"
    if model == "cma":  # without the ERG, objects are ignored
        with torch.no_grad():
            assert torch.equal(run(pol, base), run(pol, {**base, "objects": _draw(1, True)["objects"]}))


@pytest.mark.parametrize("flag", list(FLAGS.values()))
@pytest.mark.parametrize("model", MODELS)
def test_each_ablation_removes_its_input_and_only_its_input(model, flag):
    make, run = MODELS[model]
    pol = make(**{flag: True})
    base = _draw(0, model in ("cma+erg", "graph-cma"))
    for key in base:
        if FLAGS.get(key) == flag:
            other = {**base, key: _draw(1, "objects" in base)[key]}
            with torch.no_grad():
                assert torch.equal(run(pol, base), run(pol, other)), f"{model} {flag}: {key} still changes the logits"
        else:
            assert _changed_rows(run, pol, base, key).all(), f"{model} {flag}: {key} no longer changes the logits"


def _env(episodes, store, n):
    return VLNCEVectorEnv(n, episodes=episodes, scenes=store, width=16, height=16, rgb=False)


def test_episode_queue_plays_each_queued_episode_once_in_order(episodes, store):
    env = _env(episodes, store, 2)
    ids = [e.episode_id for e in episodes[:5]]
    _, info = env.reset(seed=0, options={"episode_queue": ids})
    started = list(info["episode_id"])
    assert started == ids[:2] and env.from_queue.all()
    stop = np.zeros(2, dtype=np.int64)
    for _ in range(8):
        _, _, term, _, info = env.step(stop)  # STOP at once: every other step starts a new episode
        if not term.any():
            started += [int(info["episode_id"][i]) for i in range(2) if env.from_queue[i]]
    assert started[:5] == ids
    assert not env.from_queue.any()  # the queue ran out: the idle rows replay its last episode
    assert list(info["episode_id"]) == [ids[-1], ids[-1]]
    env.reset(seed=0)  # no queue: random episodes again
    assert not env.from_queue.any()
    seen = set()
    for _ in range(20):
        _, _, term, _, info = env.step(stop)
        seen.update(int(i) for i in info["episode_id"])
    assert len(seen) > 2
    with pytest.raises(ValueError, match="episode_queue"):
        env.reset(options={"episode_queue": [10_000]})


def test_rollout_rows_do_not_depend_on_the_batch_size(episodes, store):
    ids = [e.episode_id for e in episodes[:4]]
    one = rollout(_env(episodes, store, 1), ids, LowLevelBaseline("expert", np.ones(4), 0))
    three = rollout(_env(episodes, store, 3), ids, LowLevelBaseline("expert", np.ones(4), 0))
    assert [r["episode_id"] for r in one] == ids
    assert one == three
    assert np.mean([r["success"] for r in one]) >= 0.75  # the follower reaches (almost) every goal


def test_follower_oracle_renews_its_follower_at_episode_starts(episodes, store):
    env = _env(episodes, store, 2)
    env.reset(seed=0)
    oracle = FollowerOracle()
    rows = np.arange(2)
    first = oracle(env.privileged(), rows, np.ones(2, bool))
    kept = dict(oracle.followers)
    again = oracle(env.privileged(), rows, np.array([True, False]))
    assert oracle.followers[0] is not kept[0] and oracle.followers[1] is kept[1]
    assert first.shape == again.shape == (2,) and set(first.tolist()) <= {0, 1, 2, 3}


def test_law_oracle_walks_every_reference_node_from_the_start(episodes, store):
    from tinav.actions import STOP

    env = _env(episodes[:1], store, 1)
    env.reset(seed=0, options={"episode_id": episodes[0].episode_id})
    oracle = FollowerOracle(along_path=True)
    nodes = np.asarray(episodes[0].reference_path)
    fresh = np.ones(1, bool)
    nearest = np.full(len(nodes), np.inf)
    for _ in range(400):
        act = oracle(env.privileged(), np.arange(1), fresh)
        fresh[:] = False
        p = env.privileged().position[0]
        nearest = np.minimum(nearest, np.hypot(nodes[:, 0] - p[0], nodes[:, 2] - p[2]))
        if act[0] == STOP:
            break
        env.step(act)
    assert act[0] == STOP
    assert (nearest < 0.6).all(), nearest  # every node visited, in the real physics


def test_rollout_refuses_duplicate_episodes(episodes, store):
    with pytest.raises(ValueError, match="duplicates"):
        rollout(_env(episodes, store, 1), [episodes[0].episode_id] * 2, LowLevelBaseline("expert", np.ones(4), 0))
