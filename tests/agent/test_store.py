"""The feature store: shards round-trip, a cut-off write is undone, teacher forcing over the store equals the online
loop's loss on the same frames, a DAgger round stores the policy's own frames with the oracle's labels, and a
collection cut off resumes to the same store."""

import json

import numpy as np
import pytest
import torch

from tinav.actions import STOP
from tinav.agent.agents import AgentConfig
from tinav.agent.checkpoint import load_predictor
from tinav.agent.detect import Detection
from tinav.agent.erg import erg_nodes
from tinav.agent.oracles import FollowerOracle
from tinav.agent.pretrain_rgb import load_rgb_encoder
from tinav.agent.registry import model_spec
from tinav.agent.store import Episode, FeatureStore, StoreData, StoreReplay, collect, compact_nodes, expand_nodes
from tinav.agent.text import MiniLM
from tinav.data import read_split

META = {"dtype": "float32", "nodes": True, "num_categories": 5, "rgb_shape": [4, 8], "depth_shape": [4, 8], "oracle": "geodesic"}


def _episode(rng, episode_id, length):
    return Episode(
        episode_id=episode_id,
        tokens=rng.integers(0, 30000, size=int(rng.integers(3, 9))).astype(np.int32),
        rgb=rng.normal(size=(length, 4, 8)).astype(np.float32),
        depth=rng.normal(size=(length, 4, 8)).astype(np.float32),
        nodes=rng.random((length, 5, 3)).astype(np.float32),
        prev=rng.integers(0, 5, size=length),
        oracle=rng.integers(0, 4, size=length),
        weight=rng.choice([1.0, 3.2], size=length).astype(np.float32),
    )


def test_a_store_round_trips_its_frames_and_refuses_other_encoders(tmp_path):
    rng = np.random.default_rng(0)
    eps = [_episode(rng, i, int(rng.integers(1, 7))) for i in range(7)]
    store = FeatureStore(tmp_path / "s", META)
    store.write_shard(0, eps[:4])
    store.write_shard(1, eps[4:])
    data = FeatureStore(tmp_path / "s", META).load()  # reopened from disk
    assert data.frames == sum(len(e) for e in eps) == store.frames
    for k, e in enumerate(eps):
        sl = slice(data.start[k], data.start[k] + data.length[k])
        assert data.episode_id[k] == e.episode_id and data.round[k] == (0 if k < 4 else 1)
        np.testing.assert_array_equal(data.tokens[k], e.tokens)
        for f in ("rgb", "depth", "nodes", "prev", "oracle", "weight"):
            np.testing.assert_array_equal(getattr(data, f)[sl], getattr(e, f), err_msg=f)
    assert FeatureStore(tmp_path / "s", META).load(rounds=1).frames == sum(len(e) for e in eps[:4])
    assert store.stored(1) == {4, 5, 6}
    with pytest.raises(ValueError, match="field 'oracle'"):
        FeatureStore(tmp_path / "s", {**META, "oracle": "reference path"})
    # A store written before the DAgger base was recorded was made with 0.5: it serves 0.5, not 0.75.
    FeatureStore(tmp_path / "s", {**META, "dagger_p": 0.5})
    with pytest.raises(ValueError, match="field 'dagger_p' is 0.5, this run needs 0.75"):
        FeatureStore(tmp_path / "s", {**META, "dagger_p": 0.75})


def test_float16_store_keeps_the_labels_exact_and_the_features_to_half_precision(tmp_path):
    rng = np.random.default_rng(1)
    e = _episode(rng, 3, 6)
    FeatureStore(tmp_path, {**META, "dtype": "float16"}).write_shard(0, [e])
    data = FeatureStore(tmp_path, {**META, "dtype": "float16"}).load()
    assert data.rgb.dtype == np.float16
    np.testing.assert_array_equal(data.rgb, e.rgb.astype(np.float16))
    np.testing.assert_array_equal(data.oracle, e.oracle)
    np.testing.assert_array_equal(data.weight, e.weight)


def test_a_cut_off_write_leaves_the_last_complete_shard(tmp_path):
    rng = np.random.default_rng(2)
    store = FeatureStore(tmp_path, META)
    store.write_shard(0, [_episode(rng, 0, 3)])
    (tmp_path / ".tmp-00001-99").mkdir()  # cut off while writing
    (tmp_path / "00001").mkdir()  # cut off between the rename and the index
    reopened = FeatureStore(tmp_path, META)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["00000"]
    assert reopened.frames == 3 and json.loads((tmp_path / "index.json").read_text())["shards"][0]["frames"] == 3


def test_compact_nodes_round_trip_the_erg_node_matrix():
    dets = [Detection(2, 0.7, 0.4, (0, 0, 1, 1), 0), Detection(4, 0.2, -1.0, (0, 0, 1, 1), 1)]
    x = erg_nodes(dets, num_categories=5)
    np.testing.assert_array_equal(expand_nodes(compact_nodes(x[None]))[0], x)


def test_replay_visits_every_frame_once_in_episode_order():
    rng = np.random.default_rng(4)
    eps = [_episode(rng, i, int(rng.integers(1, 9))) for i in range(11)]
    store_len = np.array([len(e) for e in eps])

    data = StoreData(
        rgb=np.zeros((store_len.sum(), 4, 8), np.float32), depth=np.zeros((store_len.sum(), 4, 8), np.float32), nodes=None,
        prev=np.zeros(store_len.sum(), np.int64), oracle=np.zeros(store_len.sum(), np.int64),
        weight=np.ones(store_len.sum(), np.float32), episode_id=np.arange(11), start=np.concatenate([[0], np.cumsum(store_len)[:-1]]),
        length=store_len, round=np.zeros(11, np.int64), tokens=[e.tokens for e in eps],
    )  # fmt: skip
    replay = StoreReplay(data, 3, rng.permutation(11))
    seen = []
    for step in replay:
        for lane in np.flatnonzero(step.active):
            seen.append(step.frame[lane])
            first = step.frame[lane] == data.start[step.episode_id[lane]]
            assert step.fresh[lane] == first
        assert (step.weight[~step.active] == 0).all()
    assert sorted(seen) == list(range(store_len.sum()))
    assert len(replay) < store_len.sum()  # three lanes side by side


# ---------------------------------------------------------------------------------------------
# With the simulator
# ---------------------------------------------------------------------------------------------
def _setup(model, tiny_dataset, predictor, rgb):
    spec = model_spec(model)
    torch.manual_seed(0)
    agent = spec.build(AgentConfig(model=model), load_predictor(predictor)[0])
    load_rgb_encoder(agent, rgb, "cpu")
    eps = read_split(tiny_dataset, "train")[0][:5]
    minilm = MiniLM()
    tokens = {e.episode_id: minilm.token_ids(e.instruction_text) for e in eps}
    feats = dict(zip(tokens, minilm.tokens_of_ids(list(tokens.values()))))
    return spec, agent, eps, tokens, feats


@pytest.fixture(scope="module")
def setup(tiny_dataset, predictor, rgb):
    return _setup("cma", tiny_dataset, predictor, rgb)


@pytest.fixture(scope="module", params=["cma", "sasra"])
def tf_setup(request, tiny_dataset, predictor, rgb):
    """cma, and SASRA, whose store also holds each frame's semantic map (built from the episode's views so far)."""
    return _setup(request.param, tiny_dataset, predictor, rgb)


def _store(tmp_path, name, spec=None):
    meta = {"dtype": "float32", "nodes": False, "num_categories": 100, "rgb_shape": [4, 128], "depth_shape": [4, 128]}
    if spec is not None and spec.semantic_map:
        meta.update(semmap=True, semmap_shape=[20, 20])
    return FeatureStore(tmp_path / name, meta)


def _online_losses(spec, agent, env, eps, feats):
    """The online loop's per-frame weighted cross-entropy under teacher forcing, by (episode id, step)."""
    n = env.num_envs
    roll = agent.rollout(n, feats)
    obs, info = env.reset(seed=0, options={"episode_queue": [e.episode_id for e in eps]})
    fresh, pending = np.ones(n, bool), np.zeros(n, bool)
    t = np.zeros(n, np.int64)
    out, ended_count = {}, 0
    while ended_count < len(eps):
        queued, ids = env.from_queue.copy(), np.asarray(info["episode_id"]).copy()
        t[fresh] = 0
        with torch.no_grad():
            decision = roll.decide(env.privileged(), obs, info, fresh)
        target = roll.oracle(env.privileged(), np.arange(n), fresh)
        w = roll.weights(target, fresh)
        ce = torch.nn.functional.cross_entropy(decision.logits, torch.from_numpy(target), reduction="none").numpy()
        for i in np.flatnonzero(queued & ~pending):
            out[(int(ids[i]), int(t[i]))] = float(ce[i] * w[i])
        act = roll.act(target.copy())
        act[~queued | pending] = STOP
        obs, _, term, trunc, info = env.step(act)
        ended = term | trunc
        ended_count += int((ended & queued & ~pending).sum())
        t += 1
        fresh, pending = pending, ended
    return out


def test_teacher_forcing_over_the_store_gives_the_online_loss_on_the_same_frames(tiny_dataset, tf_setup, tmp_path):
    spec, agent, eps, tokens, feats = tf_setup
    env = spec.make_env(tiny_dataset, "train", 2, 64, 1)
    online = _online_losses(spec, agent, env, eps, feats)
    store = _store(tmp_path, "tf", spec)
    added = collect(agent, env, eps, store, 0, 1.0, tokens, feats, shard_episodes=2, progress=False)
    data = store.load()
    assert added == data.frames == len(online)
    if spec.semantic_map:  # the maps fill in as the episode goes: more known cells at its end than at its start
        assert data.semmap.shape == (data.frames, 20, 20) and data.semmap.dtype == np.uint8
        first, last = data.semmap[data.start], data.semmap[data.start + data.length - 1]
        assert ((last > 0).sum((1, 2)) > (first > 0).sum((1, 2))).all()
    np.testing.assert_allclose(data.weight[data.start], 3.2)  # an episode's first frame weighs 3.2
    replay = StoreReplay(data, 3, np.arange(len(data.episode_id))[::-1])
    roll = agent.rollout(3, feats)
    got = {}
    for step in replay:
        with torch.no_grad():
            decision = replay.decide(roll, step)
        ce = torch.nn.functional.cross_entropy(decision.logits, torch.from_numpy(data.oracle[step.frame]), reduction="none").numpy()
        for lane in np.flatnonzero(step.active):
            k = int(np.searchsorted(data.start, step.frame[lane], side="right") - 1)
            got[(int(data.episode_id[k]), int(step.frame[lane] - data.start[k]))] = float(ce[lane] * step.weight[lane])
    assert got.keys() == online.keys()
    keys = sorted(online)
    np.testing.assert_allclose([got[k] for k in keys], [online[k] for k in keys], rtol=1e-4, atol=1e-6)
    assert sum(online.values()) > 0


def test_a_dagger_round_stores_the_policys_frames_with_the_oracles_labels(tiny_dataset, setup, tmp_path):
    spec, agent, eps, tokens, feats = setup
    env = spec.make_env(tiny_dataset, "train", 2, 64, 1)
    store = _store(tmp_path, "dagger")
    collect(agent, env, eps[:2], store, 0, 1.0, tokens, feats, progress=False)
    before = store.frames
    collect(agent, env, eps[:3], store, 1, 0.0, tokens, feats, progress=False)  # beta 0: the policy alone acts
    data = store.load()
    assert store.stored(1) == {e.episode_id for e in eps[:3]} and data.frames > before
    # Replay each round-1 episode's executed actions (the stored previous actions) in one env, asking an
    # independent follower for its action at each visited state: they are the stored labels.
    single = spec.make_env(tiny_dataset, "train", 1, 64, 1)
    differs = 0
    for k in np.flatnonzero(data.round == 1):
        sl = slice(data.start[k], data.start[k] + data.length[k])
        executed = np.append(data.prev[sl][1:] - 1, STOP)
        obs, info = single.reset(seed=0, options={"episode_queue": [int(data.episode_id[k])]})
        follow = FollowerOracle()
        labels = []
        for j, a in enumerate(executed):
            labels.append(int(follow(single.privileged(), np.arange(1), np.array([j == 0]))[0]))
            if j + 1 < len(executed):
                obs, _, term, trunc, info = single.step(np.array([a]))
                assert not (term | trunc)[0]
        np.testing.assert_array_equal(data.oracle[sl], labels)
        differs += int((data.oracle[sl][:-1] != executed[:-1]).sum())
    assert differs > 0  # the frames are the policy's own, not the oracle's path


def test_a_collection_cut_off_resumes_to_the_same_store(tiny_dataset, setup, tmp_path):
    spec, agent, eps, tokens, feats = setup
    env = spec.make_env(tiny_dataset, "train", 2, 64, 1)
    whole = _store(tmp_path, "whole")
    collect(agent, env, eps, whole, 0, 1.0, tokens, feats, progress=False)
    cut = _store(tmp_path, "cut")
    collect(agent, env, eps[:2], cut, 0, 1.0, tokens, feats, progress=False)  # the session ended here
    assert collect(agent, env, eps, _store(tmp_path, "cut"), 0, 1.0, tokens, feats, progress=False) > 0
    a, b = whole.load(), _store(tmp_path, "cut").load()
    assert sorted(a.episode_id) == sorted(b.episode_id)
    for i in a.episode_id:
        ka, kb = int(np.flatnonzero(a.episode_id == i)[0]), int(np.flatnonzero(b.episode_id == i)[0])
        sa = slice(a.start[ka], a.start[ka] + a.length[ka])
        sb = slice(b.start[kb], b.start[kb] + b.length[kb])
        np.testing.assert_array_equal(a.rgb[sa], b.rgb[sb])
        np.testing.assert_array_equal(a.oracle[sa], b.oracle[sb])
    assert collect(agent, env, eps, _store(tmp_path, "cut"), 0, 1.0, tokens, feats, progress=False) == 0  # nothing left


def test_instruction_features_do_not_depend_on_which_episodes_were_asked_for_first():
    # A resumed store run asks for the DAgger round's episodes before the teacher-forced ones an
    # uninterrupted run encoded at epoch 1: the features must be the same bits either way.
    from tinav.agent.store import InstructionTable

    minilm = MiniLM(cache_dir=None)
    texts = ["walk past the sofa and stop at the door", "turn left", "go up the stairs, then wait by the blue lamp in the hall"]
    tokens = [minilm.token_ids(t) for t in texts]
    together = InstructionTable(minilm).add([0, 1, 2], tokens)
    table = InstructionTable(minilm)
    table.add([2], tokens[2:])
    apart = table.add([1, 0], tokens[1::-1])
    for i in range(3):
        np.testing.assert_array_equal(together[i], apart[i])
    np.testing.assert_array_equal(together[0], minilm.tokens(texts[0]))
