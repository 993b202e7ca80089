"""VLN-CE's feature store: frames rendered and encoded once, then trained over for many epochs.

VLN-CE does not render every epoch: it collects trajectories once into an LMDB of frozen-encoder
features with the oracle's actions and inflection weights, trains many epochs over it, and adds
DAgger rollouts to it per iteration. A frame then costs one render and one encoder forward once,
and an epoch costs only the GRUs. This module is that store for the low-level agents (CMA, LAW and
their +ERG), and :func:`collect`, the batched pass that fills it.

The store is a folder of numpy ``.npy`` shards, read back with ``mmap_mode="r"``. Every frame has
the same fixed-size record, it is written once and read many times, and the whole store is read
in order at each epoch: an array file is the natural format, with nothing to install, and the OS
page cache keeps it in memory. LMDB's keys and transactions buy nothing for that; atomicity comes
from whole shards instead (below). Layout::

    STORE/meta.json       what the frames depend on (the encoders, the oracle, the views), and their shapes
    STORE/index.json      the complete shards: [{"name", "round", "episodes", "frames"}]
    STORE/00000/          one shard of whole episodes:
        rgb.npy           (F, P, C)  the frozen RGB CNN's feature-map cells (``--store-dtype``: float16 or float32)
        depth.npy         (F, P', C) the frozen depth CNN's cells (the waypoint predictor's)
        nodes.npy         (F, U, 3)  +ERG only: each category's (sin, cos, confidence) of the detector's best detection
        prev.npy          (F,) int8  the previous executed action + 1 (0 at an episode's first frame)
        oracle.npy        (F,) int8  the oracle's action (the label)
        weight.npy        (F,) float32 VLN-CE's inflection weight (3.2 where the oracle's action changes, and at the start)
        episodes.npy      (E, 5) int64: episode id, first frame, frames, first token, tokens
        tokens.npy        (T,) int32 the instructions' MiniLM token ids, CLS and SEP included

A shard is written into a hidden temporary folder, renamed into place, and only then listed in
``index.json`` (itself replaced atomically): a collection cut off at any point leaves the store as
its last complete shard left it, and :func:`collect` resumes by skipping the episodes already
stored for that round. Round 0 is the teacher-forced pass; round ``k`` is DAgger iteration ``k``.
"""

from __future__ import annotations

import heapq
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from tinav import timing
from tinav.actions import STOP
from tinav.agent.registry import StorePreset
from tinav.agent.semmap import MAP_CELLS
from tinav.io import atomic_write, sha256_file
from tinav.scene.categories import NUM_CATEGORIES

FORMAT = "tinav-feature-store"
VERSION = 1
_FIELDS = ("rgb", "depth", "nodes", "prev", "oracle", "weight")
# The value a meta field had in the stores written before it existed (they open as if they had it).
_LEGACY_META = {"dagger_p": 0.5}


@dataclass
class Episode:
    """One collected episode's frames (what a shard holds per episode)."""

    episode_id: int
    tokens: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    prev: np.ndarray
    oracle: np.ndarray
    weight: np.ndarray
    nodes: np.ndarray | None = None
    semmap: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.oracle)


@dataclass
class StoreData:
    """A store's frames loaded into memory, concatenated over its shards (what an epoch trains over).

    Attributes:
        rgb, depth, nodes, prev, oracle, weight: the frame fields (``nodes`` None without the ERG).
        semmap: SASRA's egocentric map per frame (uint8 labels), None for the other models.
        episode_id, start, length: per stored episode (``start`` into the frame arrays).
        round: the collection round of each episode.
        tokens: each episode's token ids.
    """

    rgb: np.ndarray
    depth: np.ndarray
    nodes: np.ndarray | None
    prev: np.ndarray
    oracle: np.ndarray
    weight: np.ndarray
    episode_id: np.ndarray
    start: np.ndarray
    length: np.ndarray
    round: np.ndarray
    tokens: list[np.ndarray]
    semmap: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return len(self.oracle)

    @property
    def nbytes(self) -> int:
        arrays = [self.rgb, self.depth, self.prev, self.oracle, self.weight]
        arrays += [a for a in (self.nodes, self.semmap) if a is not None]
        return int(sum(a.nbytes for a in arrays))


def compact_nodes(nodes: np.ndarray) -> np.ndarray:
    """``(..., U, 3 + U)`` ERG node matrices (:func:`tinav.agent.erg.erg_nodes`) → their ``(..., U, 3)`` (sin, cos, confidence)."""
    return np.ascontiguousarray(nodes[..., :3])


def expand_nodes(compact: np.ndarray) -> np.ndarray:
    """:func:`compact_nodes`' inverse: a category's one-hot is set where its confidence is positive."""
    u = compact.shape[-2]
    out = np.zeros((*compact.shape[:-1], 3 + u), np.float32)
    out[..., :3] = compact
    out[..., 3:] = np.eye(u, dtype=np.float32) * (compact[..., 2:3] > 0)
    return out


class FeatureStore:
    """A feature store folder: created with ``meta``, or opened (``meta`` must then match the stored one).

    Args:
        root: the store's folder.
        meta: what its frames depend on and their shapes; a mismatch with an existing store is a
            ``ValueError`` naming the field (a store made with other encoders or another oracle
            cannot be trained over).
    """

    def __init__(self, root: Path, meta: dict):
        self.root = Path(root)
        meta = {"format": FORMAT, "version": VERSION, **meta}
        meta_path = self.root / "meta.json"
        if meta_path.exists():
            try:
                stored = json.loads(meta_path.read_text())
            except ValueError as e:
                raise ValueError(f"{meta_path}: not a feature store's meta.json ({e})") from None
            for key in sorted(set(meta) | set(stored)):
                was, needs = stored.get(key, _LEGACY_META.get(key)), meta.get(key, _LEGACY_META.get(key))
                if was != needs:
                    raise ValueError(f"{meta_path}: field '{key}' is {was!r}, this run needs {needs!r}")
        else:
            self.root.mkdir(parents=True, exist_ok=True)
            atomic_write(meta_path, json.dumps(meta, indent=1) + "\n")
            atomic_write(self.root / "index.json", json.dumps({"shards": []}) + "\n")
        self.meta = meta
        self.shards: list[dict] = json.loads((self.root / "index.json").read_text())["shards"]
        # What a cut-off write left: temporary folders, and a shard renamed in but never listed.
        listed = {s["name"] for s in self.shards}
        for p in self.root.iterdir():
            if p.is_dir() and (p.name.startswith(".tmp-") or p.name not in listed):
                shutil.rmtree(p)

    # --- writing --------------------------------------------------------------------------------
    def write_shard(self, round_: int, episodes: list[Episode]) -> None:
        """Write ``episodes`` as one shard of ``round_``, atomically (see the module docstring)."""
        if not episodes:
            return
        name = f"{len(self.shards):05d}"
        tmp = self.root / f".tmp-{name}-{os.getpid()}"
        tmp.mkdir()
        lengths = np.array([len(e) for e in episodes])
        n_tokens = np.array([len(e.tokens) for e in episodes])
        table = np.stack(
            [
                [e.episode_id for e in episodes],
                np.concatenate([[0], np.cumsum(lengths)[:-1]]),
                lengths,
                np.concatenate([[0], np.cumsum(n_tokens)[:-1]]),
                n_tokens,
            ],
            axis=1,
        ).astype(np.int64)
        dtype = np.dtype(self.meta["dtype"])
        arrays = {
            "rgb": np.concatenate([e.rgb for e in episodes]).astype(dtype),
            "depth": np.concatenate([e.depth for e in episodes]).astype(dtype),
            "prev": np.concatenate([e.prev for e in episodes]).astype(np.int8),
            "oracle": np.concatenate([e.oracle for e in episodes]).astype(np.int8),
            "weight": np.concatenate([e.weight for e in episodes]).astype(np.float32),
            "episodes": table,
            "tokens": np.concatenate([e.tokens for e in episodes]).astype(np.int32),
        }
        if self.meta["nodes"]:
            arrays["nodes"] = np.concatenate([e.nodes for e in episodes]).astype(dtype)
        if self.meta.get("semmap"):
            arrays["semmap"] = np.concatenate([e.semmap for e in episodes]).astype(np.uint8)
        for key, a in arrays.items():
            np.save(tmp / f"{key}.npy", a)
        os.replace(tmp, self.root / name)
        self.shards.append({"name": name, "round": int(round_), "episodes": len(episodes), "frames": int(lengths.sum())})
        atomic_write(self.root / "index.json", json.dumps({"shards": self.shards}, indent=1) + "\n")

    # --- reading --------------------------------------------------------------------------------
    def _table(self, shard: dict) -> np.ndarray:
        return np.load(self.root / shard["name"] / "episodes.npy")

    def stored(self, round_: int) -> set[int]:
        """The episode ids already stored for ``round_`` (what a resumed collection skips)."""
        return {int(i) for s in self.shards if s["round"] == round_ for i in self._table(s)[:, 0]}

    @property
    def frames(self) -> int:
        return int(sum(s["frames"] for s in self.shards))

    def disk_bytes(self) -> int:
        """The bytes of the store's files on disk."""
        return int(sum(f.stat().st_size for f in self.root.rglob("*") if f.is_file()))

    def load(self, rounds: int | None = None) -> StoreData:
        """Every frame of rounds ``0 .. rounds - 1`` (all rounds: None), concatenated in memory."""
        shards = [s for s in self.shards if rounds is None or s["round"] < rounds]
        fields = [f for f in _FIELDS if f != "nodes" or self.meta["nodes"]] + (["semmap"] if self.meta.get("semmap") else [])
        cols: dict[str, list[np.ndarray]] = {f: [] for f in fields}
        ids, starts, lengths, rnds, tokens = [], [], [], [], []
        offset = 0
        for s in shards:
            folder = self.root / s["name"]
            for f in fields:
                cols[f].append(np.load(folder / f"{f}.npy", mmap_mode="r"))
            table = self._table(s)
            toks = np.load(folder / "tokens.npy")
            ids.append(table[:, 0])
            starts.append(table[:, 1] + offset)
            lengths.append(table[:, 2])
            rnds.append(np.full(len(table), s["round"]))
            tokens += [toks[a : a + n] for a, n in table[:, 3:5]]
            offset += s["frames"]

        def cat(key: str, empty_shape: tuple) -> np.ndarray:
            return np.concatenate(cols[key]) if cols.get(key) else np.zeros(empty_shape, self.meta["dtype"])

        int_cat = lambda xs: np.concatenate(xs).astype(np.int64) if xs else np.zeros(0, np.int64)  # noqa: E731
        return StoreData(
            rgb=cat("rgb", (0, *self.meta["rgb_shape"])),
            depth=cat("depth", (0, *self.meta["depth_shape"])),
            nodes=cat("nodes", (0, self.meta["num_categories"], 3)) if self.meta["nodes"] else None,
            prev=np.concatenate(cols["prev"]).astype(np.int64) if shards else np.zeros(0, np.int64),
            oracle=np.concatenate(cols["oracle"]).astype(np.int64) if shards else np.zeros(0, np.int64),
            weight=np.concatenate(cols["weight"]) if shards else np.zeros(0, np.float32),
            episode_id=int_cat(ids),
            start=int_cat(starts),
            length=int_cat(lengths),
            round=int_cat(rnds),
            tokens=tokens,
            semmap=(np.concatenate(cols["semmap"]) if shards else np.zeros((0, *self.meta["semmap_shape"]), np.uint8))
            if self.meta.get("semmap")
            else None,
        )


# ---------------------------------------------------------------------------------------------
# Collection: all envs in one batched pass
# ---------------------------------------------------------------------------------------------
def collect(
    agent,
    env,
    episodes,
    store: FeatureStore,
    round_: int,
    beta: float,
    tokens: dict[int, np.ndarray],
    text_feats: dict[int, np.ndarray],
    seed: int = 0,
    shard_episodes: int = 256,
    progress: bool = True,
) -> int:
    """Play ``episodes`` (the split's ``Episode`` objects) in the vector ``env`` and store their frames as round ``round_``.

    Each step, every row's view is encoded once by the agent's frozen encoders (batched), the
    oracle labels it, and the executed action is the oracle's with probability ``beta``, else the
    current policy's greedy one (DAgger; ``beta`` 1 is teacher forcing and runs no policy). The
    draw is seeded by ``(seed, round, episode id)``, so an episode's frames do not depend on the row
    it ran in, and a collection cut off resumes where its last shard ended. Returns the frames added.

    Args:
        agent: a low-level agent (:class:`tinav.agent.lowlevel.LowLevelAgent`).
        env: its ``tinav/VLNCE-v0`` vector env on the episodes' split.
        episodes: the episodes to play (those already stored for this round are skipped).
        store: where the frames go.
        round_: 0 for the teacher-forced pass, ``k`` for DAgger iteration ``k``.
        beta: the probability that the oracle's action is executed.
        tokens: each episode's instruction token ids by episode id (:meth:`tinav.agent.text.MiniLM.token_ids`).
        text_feats: MiniLM token features by episode id (the policy reads them when ``beta < 1``).
        seed: seed of the mixture's draws.
        shard_episodes: episodes per shard (the unit of atomic writing and of resuming).
        progress: show a progress bar.
    """
    done = store.stored(round_)
    todo = [e for e in episodes if e.episode_id not in done]
    if not todo:
        return 0
    by_id = {e.episode_id: e for e in todo}
    n = env.num_envs
    rows = np.arange(n)
    roll = agent.rollout(n, text_feats)
    obs, info = env.reset(seed=seed, options={"episode_queue": [e.episode_id for e in todo]})
    fresh, pending = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    prev = np.zeros(n, dtype=np.int64)
    buffers: list[list] = [[] for _ in rows]
    draws: list[np.random.Generator | None] = [None] * n
    batch: list[Episode] = []
    added, finished = 0, 0
    bar = tqdm(total=len(todo), desc=f"store round {round_} (beta {beta:.2f})", disable=not progress, leave=False)
    while finished < len(todo):
        queued = env.from_queue.copy()
        ids = np.asarray(info["episode_id"]).copy()
        view = env.privileged()
        with torch.no_grad():
            if beta < 1.0:
                decision = roll.decide(view, obs, info, fresh)
                feats, nodes, greedy = decision.features, decision.nodes, decision.logits.argmax(-1).numpy()
                semmap = decision.semmap
            else:
                feats = agent.features(obs)
                with timing.section("detector + ERG nodes"):
                    nodes = agent.nodes(view, rows, obs) if agent.spec.with_erg else None
                semmap = roll.semantic_map(view, obs, fresh) if agent.spec.semantic_map else None
                greedy = None
        with timing.section("oracle"):
            target = roll.oracle(view, rows, fresh)
        weight = roll.weights(target, fresh)
        prev[fresh] = 0
        act = target.copy()
        rgb, depth = (f.numpy() for f in feats)
        for i in np.flatnonzero(queued & ~pending):
            if fresh[i]:
                buffers[i] = []
                draws[i] = np.random.default_rng([seed, round_, int(ids[i])])
            if greedy is not None and draws[i].random() >= beta:
                act[i] = greedy[i]
            frame = (rgb[i], depth[i], None if nodes is None else compact_nodes(nodes[i]), prev[i], target[i], weight[i])
            frame += (None if semmap is None else semmap[i],)
            buffers[i].append(frame)
        roll.act(act)
        prev = act + 1
        act[~queued | pending] = STOP  # idle rows, and rows whose next step only resets them
        with timing.section("env: other (python)"):
            obs, _, term, trunc, info = env.step(act)
        ended = term | trunc
        for i in np.flatnonzero(ended & queued & ~pending):
            frames = buffers[i]
            ep = by_id[int(ids[i])]
            batch.append(
                Episode(
                    episode_id=ep.episode_id,
                    tokens=np.asarray(tokens[ep.episode_id], np.int32),
                    rgb=np.stack([f[0] for f in frames]),
                    depth=np.stack([f[1] for f in frames]),
                    nodes=None if nodes is None else np.stack([f[2] for f in frames]),
                    prev=np.array([f[3] for f in frames]),
                    oracle=np.array([f[4] for f in frames]),
                    weight=np.array([f[5] for f in frames]),
                    semmap=None if semmap is None else np.stack([f[6] for f in frames]),
                )
            )
            added += len(frames)
            finished += 1
            bar.update(1)
            if len(batch) >= shard_episodes:
                store.write_shard(round_, batch)
                batch = []
        fresh, pending = pending, ended
    store.write_shard(round_, batch)
    bar.close()
    return added


# ---------------------------------------------------------------------------------------------
# Replay: a store epoch's frames in lanes of episodes
# ---------------------------------------------------------------------------------------------
@dataclass
class ReplayStep:
    """One step of :class:`StoreReplay`: a frame per lane (inactive lanes hold frame 0 with weight 0)."""

    frame: np.ndarray
    episode_id: np.ndarray
    fresh: np.ndarray
    active: np.ndarray
    weight: np.ndarray


class StoreReplay:
    """A store's episodes packed into ``lanes`` that play them back to back, as the envs' rows do online.

    Each lane takes the next episode of ``order`` when its current one ends, so every stored frame
    is visited once per epoch, in its episode's order, and the recurrent state resets at each
    episode's first frame. Truncated backpropagation then runs over the steps as the online loop does.

    Args:
        data: the loaded store.
        lanes: episodes side by side (the batch).
        order: the episodes' order (indices into ``data``'s episodes), e.g. a seeded permutation.
    """

    def __init__(self, data: StoreData, lanes: int, order: np.ndarray):
        heap = [(0, lane) for lane in range(lanes)]
        seqs: list[list[int]] = [[] for _ in range(lanes)]
        for e in order:
            t, lane = heapq.heappop(heap)
            seqs[lane].append(int(e))
            heapq.heappush(heap, (t + int(data.length[e]), lane))
        steps = max((sum(int(data.length[e]) for e in s) for s in seqs), default=0)
        self.frame = np.zeros((steps, lanes), np.int64)
        self.episode = np.full((steps, lanes), -1, np.int64)
        self.fresh = np.ones((steps, lanes), bool)
        for lane, seq in enumerate(seqs):
            if not seq:
                continue
            frames = np.concatenate([data.start[e] + np.arange(data.length[e]) for e in seq])
            firsts = np.concatenate([np.arange(data.length[e]) == 0 for e in seq])
            self.frame[: len(frames), lane] = frames
            self.episode[: len(frames), lane] = np.repeat([data.episode_id[e] for e in seq], [data.length[e] for e in seq])
            self.fresh[: len(frames), lane] = firsts
        self.data = data

    def __len__(self) -> int:
        return len(self.frame)

    def __iter__(self):
        for t in range(len(self)):
            active = self.episode[t] >= 0
            frame = self.frame[t]
            yield ReplayStep(
                frame=frame,
                episode_id=np.where(active, self.episode[t], 0),
                fresh=self.fresh[t],
                active=active,
                weight=np.where(active, self.data.weight[frame], 0.0).astype(np.float32),
            )

    def decide(self, roll, step: ReplayStep):
        """The rollout's decision on ``step``'s stored frames, with the stored previous actions."""
        d = self.data
        roll.prev = torch.from_numpy(np.where(step.active, d.prev[step.frame], 0))
        feats = (torch.from_numpy(np.asarray(d.rgb[step.frame])), torch.from_numpy(np.asarray(d.depth[step.frame])))
        nodes = expand_nodes(np.asarray(d.nodes[step.frame], np.float32)) if d.nodes is not None else None
        semmap = np.asarray(d.semmap[step.frame]) if d.semmap is not None else None
        return roll.decide_features(feats, step.episode_id, step.fresh, nodes, semmap)


# ---------------------------------------------------------------------------------------------
# A training run's store: what it depends on, its rounds, and the instruction features it trains with
# ---------------------------------------------------------------------------------------------
class InstructionTable:
    """MiniLM token features by episode id, computed once per episode from its token ids (a store's, or the split's).

    Each episode is encoded alone (no padding, no batch partners): its features are then the same
    bits whichever episodes a run asked for first, so a resumed run trains on the features an
    uninterrupted one did (padded batches differ in the last float bits with their composition).
    """

    def __init__(self, minilm):
        self.minilm = minilm
        self.feats: dict[int, np.ndarray] = {}

    def add(self, ids, tokens, progress: bool = False) -> dict[int, np.ndarray]:
        """Encode the episodes ``ids`` (with their ``tokens``) not seen yet; returns the whole table."""
        todo = {int(i): t for i, t in zip(ids, tokens) if int(i) not in self.feats}
        feats = self.minilm.tokens_of_ids(list(todo.values()), batch_size=1, progress=progress and len(todo) > 64)
        self.feats.update(zip(todo, feats))
        return self.feats


def round_episodes(sizes: StorePreset, train_eps: list, round_: int, seed: int) -> list:
    """The train episodes collected in ``round_``: the preset's teacher-forced share, or a DAgger iteration's draw."""
    n = (len(train_eps) if sizes.episodes is None else sizes.episodes) if round_ == 0 else sizes.dagger_episodes
    if n >= len(train_eps):
        return list(train_eps)
    pick = np.random.default_rng([seed, 104729, round_]).choice(len(train_eps), n, replace=False)
    return [train_eps[i] for i in np.sort(pick)]


def store_meta(
    agent,
    train_split: Path,
    view_size: int,
    dtype: str,
    dagger_p: float,
    predictor: Path | None,
    rgb: Path | None,
    detector: str,
    seed: int,
) -> dict:
    """What a store's frames depend on (a store is reused only when all of it matches) and their shapes.

    Args:
        agent: the low-level agent whose frozen encoders make the frames.
        train_split: the train split's episode file (its hash is recorded).
        view_size: the views' size in pixels.
        dtype: the features' dtype (``float16`` or ``float32``).
        dagger_p: DAgger's mixture base: the rounds' frames depend on their ``beta = p^round``.
        predictor: the frozen depth CNN's file (the waypoint predictor's).
        rgb: the frozen RGB CNN's file (None: none).
        detector: the ERG's detector (recorded with ``seed`` for the semantic models).
        seed: the run's seed.
    """
    spec = agent.spec
    probe = {"rgb": np.zeros((1, view_size, view_size, 3), np.uint8), "depth": np.zeros((1, view_size, view_size, 1), np.float32)}
    r, d = agent.features(probe)
    return {
        "dtype": dtype,
        "view_size": view_size,
        "train_split": sha256_file(train_split),
        "oracle": "reference path, nearest node ahead (LAW)" if spec.along_path else "geodesic (CMA)",
        "dagger_p": dagger_p,
        "predictor": sha256_file(predictor) if predictor is not None else None,
        "rgb_encoder": sha256_file(rgb) if rgb is not None else None,
        "nodes": spec.with_erg,
        "detector": f"{detector}, seed {seed}" if spec.semantic else None,
        "num_categories": NUM_CATEGORIES,
        "rgb_shape": list(r.shape[1:]),
        "depth_shape": list(d.shape[1:]),
        # Only SASRA's stores have the key, so the stores made before it still open.
        **({"semmap": True, "semmap_shape": [MAP_CELLS, MAP_CELLS]} if spec.semantic_map else {}),
    }


def bytes_per_frame(meta: dict) -> int:
    """A frame's bytes in a store of ``meta`` (:func:`store_meta`)."""
    item = np.dtype(meta["dtype"]).itemsize
    cells = int(np.prod(meta["rgb_shape"]) + np.prod(meta["depth_shape"]))
    semmap = int(np.prod(meta["semmap_shape"])) if meta.get("semmap") else 0
    return cells * item + (meta["num_categories"] * 3 * item if meta["nodes"] else 0) + semmap + 6


def open_store(root: Path, meta: dict, sizes: StorePreset, train_eps: list) -> FeatureStore:
    """The store at ``root`` (``--store``), its expected size printed and checked against the free disk."""
    try:
        store = FeatureStore(root, meta)
    except ValueError as e:
        raise SystemExit(f"--store {root}: {e}") from None
    tf = len(train_eps) if sizes.episodes is None else min(sizes.episodes, len(train_eps))
    episodes = tf + sizes.iterations * min(sizes.dagger_episodes, len(train_eps))
    steps = [len(e.gt_actions) for e in train_eps if e.gt_actions is not None] or [60]
    frames = int(episodes * np.mean(steps))
    need = frames * bytes_per_frame(meta)
    free = shutil.disk_usage(root).free + store.disk_bytes()
    gib = need / 2**30
    print(f"feature store {root}: about {frames:,} frames ({episodes:,} episodes), {gib:.2f} GiB on disk and in memory", flush=True)
    if need > 0.9 * free:
        raise SystemExit(f"--store {root}: needs about {gib:.1f} GiB, {free / 2**30:.1f} GiB free (--store-dtype float16 halves it)")
    return store


def store_phase(
    agent, env, store: FeatureStore, train_eps: list, table: InstructionTable, epoch: int, sizes: StorePreset, seed: int, progress: bool
) -> StoreData:
    """Collect whatever rounds epoch ``epoch`` needs and the store lacks (resumable), and load them."""
    last = sizes.round_of(epoch)
    for k in range(last + 1):
        episodes = round_episodes(sizes, train_eps, k, seed)
        done = store.stored(k)
        todo = [e for e in episodes if e.episode_id not in done]
        if not todo:
            continue
        tokens = [table.minilm.token_ids(e.instruction_text) for e in todo]
        feats = table.add([e.episode_id for e in todo], tokens, progress=progress)
        by_id = dict(zip([e.episode_id for e in todo], tokens))
        collect(agent, env, todo, store, k, sizes.beta(k), by_id, feats, seed=seed, progress=progress)
    data = store.load(rounds=last + 1)
    table.add(data.episode_id, data.tokens, progress=progress)
    return data
