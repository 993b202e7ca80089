"""Headless demo videos of an agent following an instruction: ``python -m tinav.demo``.

One episode of a split is played by an agent (the shortest-path ``expert``, VLN-CE's ``random``
baseline, a trained ``checkpoint``, or an agent shipped with tinav, :mod:`tinav.agent.zoo`) and every
frame of its motion is rendered to an H.264 MP4 (or a GIF with ``--gif``), with no display::

    python -m tinav.demo --data DATA --split val_unseen --agent checkpoint --checkpoint runs/demo/last.pt --out demo.mp4
    python -m tinav.demo --data DATA --split val_unseen --agent graph-cma-r2r --first-success --out demo.mp4

``--first-success`` films the first episode of the split, in file order from ``--episode`` on, that the
agent completes: the episodes are played one by one without rendering (the same env and seed as the
filmed run, so the filmed episode is the one that succeeded) until one does.

A frame holds four panels (see :func:`tinav.viz.panels.layout`): the egocentric RGB view and the colour-mapped
depth, rendered at the panel size for the frame's pose (the agent itself observes at its own,
smaller size); a top-down map with the room names, the reference path (green), the goal radius,
the trajectory so far (red), the agent's arrow and, for waypoint agents, the candidate waypoints
of the current decision (the chosen one highlighted); and a text panel with the instruction
(its words shaded by the agent's text attention, where it has one), the step counter and the
distance to goal, and, held for a second at the end, the episode's metrics. A Graph-CMA agent
(``actor.last["erg"]``) adds a strip of its most attended object categories.

The motion is smooth: a waypoint decision's turn is interpolated at most 15° per frame, then
every 0.25 m forward step of the move is one frame; a low-level step is one frame. The same
arguments give the same frames. The output is written to a temporary file next to it and renamed
when complete, so a failed run never leaves a half-written video.

The panels, their composition and the video writer live in :mod:`tinav.viz` (``panels``, ``video``,
shared with ``demos/house_tour.py``); this module plays the episode (:func:`episode_moments`),
turns its moments into frames (:class:`EpisodeRenderer`) and holds the CLI.
"""

from __future__ import annotations

import math
import re
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from tqdm import tqdm

import tinav.envs
from tinav import cli
from tinav.actions import TURN_ANGLE, wrap_angle
from tinav.agent.text import MiniLM, token_words, word_weights
from tinav.agent.zoo import SHIPPED, ShippedName, shipped_checkpoint
from tinav.data import DatasetFormatError, read_split, split_path
from tinav.envs.view import Privileged
from tinav.io import strict_json
from tinav.metrics import METRIC_KEYS
from tinav.runtime import init_taichi
from tinav.viz.colors import GOAL_RING, GREEN, RED
from tinav.viz.panels import MapPanel, TextPanel, ViewPanels, compose, erg_panel, layout, region_size, semantic_map_panel
from tinav.viz.video import VideoOutput

TURN_STEP = TURN_ANGLE  # at most this much turn per frame
UNIFORM_FREQ = (0.05, 0.65, 0.15, 0.15)  # random agent's action frequencies without a train split
MIN_SIZE = (128, 72)
MAX_SIZE = (3840, 2160)  # 4K UHD: the frame buffers and panels grow with it


@dataclass
class DemoConfig:
    """Render a video of an agent following one instruction (headless)."""

    data: Path
    """Dataset folder (``python -m tinav.data generate``)."""
    split: str = "val_unseen"
    """Which split."""
    episode: int | None = None
    """Episode id (default: the split's first episode)."""
    agent: Literal["expert", "random", "checkpoint", ShippedName] = "expert"
    """Who acts: the shortest-path follower, VLN-CE's random baseline, a trained checkpoint, or an agent shipped
    with tinav (``python -m tinav.agent.zoo list``)."""
    checkpoint: Path | None = None
    """Trained checkpoint (``last.pt`` or ``best.pt``), for ``--agent checkpoint``."""
    first_success: bool = False
    """Film the first episode, in the split's order from ``--episode`` on, that the agent completes (each is played
    without rendering until one succeeds)."""
    out: Path = Path("demo.mp4")
    """The video to write: H.264 MP4, or GIF with ``--gif`` (the suffix is not looked at)."""
    fps: Annotated[int, cli.at_least(1, 120)] = 10
    """Frames per second (1 to 120)."""
    size: str = "1280x720"
    """Video size ``WxH`` in pixels, both even, from 128x72 up to 3840x2160."""
    gif: bool = False
    """Write a GIF instead of an MP4."""
    png_every: Annotated[int | None, cli.at_least(1)] = None
    """Also write every N-th frame as a PNG into ``<out stem>_frames/``."""
    max_frames: Annotated[int | None, cli.at_least(1)] = None
    """Stop after this many frames."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of the env reset and of the random agent."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi, torch and encoder threads (default: every core)."""


# ---------------------------------------------------------------------------------------------
# Arguments and output checks
# ---------------------------------------------------------------------------------------------
def parse_size(size: str) -> tuple[int, int]:
    """``"WxH"`` as ``(W, H)``; a one-line ``SystemExit`` unless both are even and within ``MIN_SIZE`` .. ``MAX_SIZE``."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(size))
    if m is None:
        raise SystemExit(f"--size {size!r}: expected WxH, e.g. 1280x720")
    w, h = int(m.group(1)), int(m.group(2))
    if w % 2 or h % 2:
        raise SystemExit(f"--size {size}: width and height must both be even (H.264 with yuv420p)")
    if w < MIN_SIZE[0] or h < MIN_SIZE[1]:
        raise SystemExit(f"--size {size}: at least {MIN_SIZE[0]}x{MIN_SIZE[1]}")
    if w > MAX_SIZE[0] or h > MAX_SIZE[1]:
        raise SystemExit(f"--size {size}: at most {MAX_SIZE[0]}x{MAX_SIZE[1]}")
    return w, h


# ---------------------------------------------------------------------------------------------
# The episode
# ---------------------------------------------------------------------------------------------
@dataclass
class Moment:
    """One frame's state of the episode.

    Attributes:
        position: agent floor position ``(3,)``.
        heading: agent heading, radians.
        trajectory: ``(n, 3)`` positions so far.
        steps: env steps taken (decisions, for a waypoint agent).
        forward_steps: low-level path entries so far (``len(trajectory) - 1``).
        distance: geodesic distance to goal, metres.
        decision: the overlay of the decision being carried out (see :func:`snapshot`).
        metrics: the episode's metrics, on the final frames.
    """

    position: np.ndarray
    heading: float
    trajectory: np.ndarray
    steps: int
    forward_steps: int
    distance: float
    decision: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, float] | None = None


def _numpy(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x)


def _get(obj, name: str):
    return obj[name] if isinstance(obj, dict) else getattr(obj, name)


def snapshot(last: dict, position: np.ndarray, heading: float) -> dict[str, Any]:
    """What a frame draws of an actor's decision (``actor.last``) taken at a pose.

    Returns:
        ``waypoints`` ``(K', 3)`` world points of the valid candidates, ``chosen`` (index into
        them or None), ``stop`` (the decision was STOP), ``text`` ``(M,)`` token attention, and
        ``erg`` ``(labels, text-keyed object weights, detected or None)``, ``semmap`` ``(K, K)`` (SASRA's map); each only
        where the actor provides it.
    """
    out: dict[str, Any] = {}
    cands = last.get("candidates")
    if cands is not None:
        head, dist, mask = (_numpy(_get(cands, k))[0] for k in ("heading", "distance", "mask"))
        choice = int(_numpy(last["choice"]).reshape(-1)[0]) if last.get("choice") is not None else None
        valid = np.flatnonzero(mask)
        ang = heading + head[valid]
        out["waypoints"] = position[None] + np.stack([-np.sin(ang) * dist[valid], np.zeros(len(valid)), -np.cos(ang) * dist[valid]], 1)
        out["chosen"] = int(np.flatnonzero(valid == choice)[0]) if choice is not None and choice in valid else None
        out["stop"] = choice is not None and choice >= len(mask)
    text = (last.get("attention") or {}).get("text")
    if text is not None:
        out["text"] = _numpy(text).reshape(-1, _numpy(text).shape[-1])[0].astype(np.float64)
    erg = last.get("erg")
    if erg:
        # The text-keyed Ô's weights (what the ERG issue's selectivity measures) and which categories were detected.
        weights = erg.get("text_keyed", erg["beta"])
        detected = None if erg.get("nodes") is None else _numpy(erg["nodes"])[0][:, 2] > 0
        out["erg"] = (list(erg["labels"]), _numpy(weights), detected)
    if last.get("semmap") is not None:
        out["semmap"] = _numpy(last["semmap"])[0]
    return out


def episode_moments(env, actor, episode_id: int, seed: int, waypoint: bool) -> Iterator[Moment]:
    """Play one episode and yield the frames' states of its smooth motion, then the final one with metrics.

    The first moment is the start pose (with the first decision's overlay). After every env
    step: a waypoint decision's turn, at most 15° per frame, then one moment per forward step;
    a low-level step is one moment. The last moment carries ``metrics`` (an episode cut short
    by its consumer never gets there).
    """
    obs, info = env.reset(seed=seed, options={"episode_id": episode_id})
    view = env.privileged()
    fresh = np.array([True])

    def dist(p: np.ndarray) -> float:
        f = view.field[0]
        return float(f.distance(p)) if f is not None else float("nan")

    actions = actor.act(env, obs, info, fresh)
    decision = snapshot(actor.last, view.position[0].copy(), float(view.heading[0]))
    path = np.stack(view.path[0])
    yield Moment(view.position[0].copy(), float(view.heading[0]), path, 0, 0, float(view.distance[0]), decision)
    while True:
        h0, p0, n0 = float(view.heading[0]), view.position[0].copy(), len(view.path[0])
        obs, _, term, trunc, info = env.step(actions)
        view = env.privileged()
        fresh = np.array([False])
        h1 = float(view.heading[0])
        path = np.stack(view.path[0])
        steps = int(view.steps[0])
        if waypoint:
            delta = wrap_angle(h1 - h0)
            n_turn = int(math.ceil(abs(delta) / TURN_STEP - 1e-9))
            moves = len(path) > n0
            for i in range(1, n_turn + (0 if moves else 1)):
                yield Moment(p0, h0 + delta * i / n_turn, path[:n0], steps, n0 - 1, dist(p0), decision)
        for j in range(n0, len(path)):
            d = float(view.distance[0]) if j == len(path) - 1 else dist(path[j])
            yield Moment(path[j].copy(), h1, path[: j + 1], steps, j, d, decision)
        if term[0] or trunc[0]:
            break
        actions = actor.act(env, obs, info, fresh)
        decision = snapshot(actor.last, view.position[0].copy(), h1)
    metrics = {k: float(np.asarray(info[k])[0]) for k in METRIC_KEYS if k in info}
    metrics["stopped"] = float(bool(term[0]))
    pos, heading = view.position[0].copy(), float(view.heading[0])
    yield Moment(pos, heading, path, int(view.steps[0]), len(path) - 1, float(view.distance[0]), decision, metrics)


def metric_lines(metrics: dict[str, float]) -> list[str]:
    """The final frames' metric items: SR, SPL, NE, TL, nDTW."""
    items = []
    for key, name, fmt in (
        ("success", "SR", "{:.0f}"),
        ("spl", "SPL", "{:.2f}"),
        ("navigation_error", "NE", "{:.2f} m"),
        ("trajectory_length", "TL", "{:.2f} m"),
        ("ndtw", "nDTW", "{:.2f}"),
    ):
        if key in metrics and math.isfinite(metrics[key]):
            items.append(f"{name} {fmt.format(metrics[key])}")
    if not items:
        return ["no metrics (no goal in this split)"]
    verdict = "SUCCESS" if metrics.get("success", 0.0) > 0 else "FAILURE"
    return [verdict if metrics.get("stopped", 1.0) else f"{verdict} (step limit)", *items]


class EpisodeRenderer:
    """Turn :class:`Moment` s of one episode into frames.

    Args:
        size: ``(width, height)`` of the video.
        view: the env's :class:`~tinav.envs.view.Privileged` view at the episode's start (house, episode, sensor and success
            settings of row 0).
        agent_name: shown in the header.
        split: shown in the header.
        waypoint: the agent decides waypoints (status shows decisions and forward steps).
        tokenizer: MiniLM's tokenizer, to map token attention onto words.
        threads: Taichi threads.
    """

    def __init__(self, size: tuple[int, int], view: Privileged, agent_name: str, split: str, waypoint: bool, tokenizer=None, threads=None):
        self.w, self.h = size
        self.sensors, self.waypoint = view.sensors, waypoint
        self.scene, self.episode = view.scene[0], view.episode[0]
        base = layout(self.w, self.h)
        vw, vh = region_size(base["rgb"])
        self.views = ViewPanels(vw, vh, view.sensors.sensor_height, view.sensors.max_depth, threads)
        self.map = MapPanel(self.scene, *region_size(base["map"]))
        e = self.episode
        header = f"{split} | episode {e.episode_id} | {e.scene_id} | {agent_name}"
        self.texts = {
            erg: TextPanel(*region_size(layout(self.w, self.h, erg)["text"]), header, e.instruction_text, self.h) for erg in (False, True)
        }
        self.n_words = len(self.texts[False].words)
        self.tokenizer = tokenizer
        self._token_words: dict[int, np.ndarray] = {}

    def _weights(self, attn: np.ndarray | None) -> np.ndarray | None:
        if attn is None:
            return None
        m = len(attn)
        if m not in self._token_words:
            self._token_words[m] = token_words(self.episode.instruction_text, m, self.tokenizer)
        return word_weights(attn, self._token_words[m], self.n_words)

    def frame(self, m: Moment) -> np.ndarray:
        """The frame of one moment."""
        e, dec = self.episode, m.decision
        strip = "erg" in dec or "semmap" in dec  # the text panel's lower part shows the ERG or SASRA's map
        regions = layout(self.w, self.h, erg=strip)
        rgb, depth = self.views(self.scene, m.position, m.heading)
        paths = [] if e.reference_path is None else [(np.asarray(e.reference_path), GREEN, True)]
        paths.append((m.trajectory, RED))
        points = [] if e.goal_position is None else [(np.asarray(e.goal_position), GOAL_RING, self.sensors.success_distance)]
        top = self.map.draw(paths, points, (m.position, m.heading), dec.get("waypoints"), dec.get("chosen"), bool(dec.get("stop")))
        dist = f"{m.distance:.2f} m" if math.isfinite(m.distance) else "n/a"
        if self.waypoint:
            status = f"decision {m.steps} | {m.forward_steps} steps | to goal {dist}"
        else:
            status = f"step {m.steps} | to goal {dist}"
        final = color = None
        if m.metrics is not None:
            final = metric_lines(m.metrics)
            color = GREEN if m.metrics.get("success", 0.0) > 0 else (255, 120, 90)
        panels = {"rgb": rgb, "depth": depth, "map": top}
        panels["text"] = self.texts[strip].draw(self._weights(dec.get("text")), status, final, color)
        if "erg" in dec:
            labels, weights, detected = dec["erg"]
            panels["erg"] = erg_panel(*region_size(regions["erg"]), labels, weights, self.h, detected)
        elif "semmap" in dec:
            panels["erg"] = semantic_map_panel(*region_size(regions["erg"]), dec["semmap"], self.h)
        return compose(self.w, self.h, panels, regions, {"rgb": "RGB", "depth": "depth", "map": "map"})


# ---------------------------------------------------------------------------------------------
# Agents
# ---------------------------------------------------------------------------------------------
def checkpoint_of(cfg: DemoConfig) -> Path | None:
    """The checkpoint file that acts: ``--checkpoint``, a shipped agent's file, or None for the baselines."""
    return shipped_checkpoint(cfg.agent) if cfg.agent in SHIPPED else cfg.checkpoint


def make_actor(cfg: DemoConfig, episodes) -> tuple[Any, str, int, bool, Any, bool]:
    """The actor, env id, observation size, whether it decides waypoints, MiniLM's tokenizer, and semantic sensing."""
    from tinav.agent import actors  # lazy: torch, which the expert and random agents do not need

    checkpoint = checkpoint_of(cfg)
    if checkpoint is not None:
        from tinav.agent.agents import text_features  # lazy: the agents (torch)
        from tinav.agent.checkpoint import load_agent  # lazy: the agents (torch)

        agent, acfg = load_agent(checkpoint)
        minilm = MiniLM()
        actor = actors.PolicyActor(agent, text_features(minilm, episodes, False))
        spec = agent.spec
        return actor, spec.env_id, acfg.view_size, spec.level == "waypoint", minilm.tokenizer, spec.semantic
    freq, forward_steps = np.ones(4), 0
    if cfg.agent == "random":
        from tinav.eval import train_action_statistics  # lazy: the eval stack, for the random agent only

        try:
            freq, forward_steps = train_action_statistics(cfg.data)
        except SystemExit:  # no train split: VLN-CE's R2R frequencies, roughly
            freq, forward_steps = np.array(UNIFORM_FREQ), 0
    return actors.LowLevelBaseline(cfg.agent, freq, forward_steps, cfg.seed), "tinav/VLNCE-v0", 32, False, None, False


def _validate(cfg: DemoConfig) -> tuple[tuple[int, int], Path, list]:
    """Check every argument before anything heavy runs.

    Returns:
        The size, the split file and the episodes to play: the one filmed, or with ``--first-success`` those from it on.
    """
    size = parse_size(cfg.size)
    cli.check_flags(cfg)
    cli.check_output_file(cfg.out, "--out", parents=False)  # the video writer creates no folders
    if cfg.agent == "checkpoint":
        if cfg.checkpoint is None:
            raise SystemExit("--agent checkpoint needs --checkpoint PATH")
        if not Path(cfg.checkpoint).is_file():
            raise SystemExit(f"{cfg.checkpoint}: no such checkpoint file")
    elif cfg.checkpoint is not None:
        raise SystemExit(f"--checkpoint: only for --agent checkpoint (--agent {cfg.agent} brings its own)")
    if cfg.agent in SHIPPED:
        shipped_checkpoint(cfg.agent)
    if cfg.first_success and cfg.agent == "random":
        raise SystemExit("--first-success: not with --agent random (its draws differ between the search and the filmed play)")
    split_file = split_path(cfg.data, cfg.split)
    try:
        episodes, _ = read_split(cfg.data, cfg.split)
    except DatasetFormatError as e:
        raise SystemExit(f"{e} (--data {cfg.data} --split {cfg.split})") from None
    if not episodes:
        raise SystemExit(f"{split_file}: the split has no episodes")
    first = 0
    if cfg.episode is not None:
        match = [i for i, e in enumerate(episodes) if e.episode_id == cfg.episode]
        if not match:
            ids = sorted(e.episode_id for e in episodes)
            span = f"ids {ids[0]}..{ids[-1]}, {len(ids)} episodes"
            raise SystemExit(f"episode {cfg.episode} is not in split {cfg.split} ({split_file}: {span})")
        first = match[0]
    return size, split_file, episodes[first:] if cfg.first_success else [episodes[first]]


def first_success(env, actor, episodes, seed: int, waypoint: bool, progress: bool) -> tuple[Any, int, dict]:
    """The first of ``episodes`` that ``actor`` completes, played unrendered, how many were played, and its metrics.

    Raises:
        SystemExit: none of them succeeds.
    """
    bar = tqdm(episodes, desc="--first-success", unit="episode", disable=not progress, leave=False)
    for tried, episode in enumerate(bar, 1):
        metrics = {}
        for m in episode_moments(env, actor, episode.episode_id, seed, waypoint):
            metrics = m.metrics or metrics
        if metrics.get("success", 0.0) > 0:
            bar.close()
            return episode, tried, metrics
    raise SystemExit(f"--first-success: the agent completes none of the {len(episodes)} episodes played")


def render_demo(cfg: DemoConfig, progress: bool | None = None) -> dict:
    """Play the episode, write the video and return a summary (out, frames, seconds, metrics).

    Args:
        cfg: the arguments.
        progress: a tqdm bar over frames (None: when stderr is a terminal).
    """
    import torch  # lazy: heavy, and only the seeding and thread count need it here

    t0 = time.perf_counter()
    size, _, episodes = _validate(cfg)
    threads = init_taichi(cfg.threads)
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    actor, env_id, view, waypoint, tokenizer, semantic = make_actor(cfg, episodes)
    spec = getattr(getattr(actor, "agent", None), "spec", None)  # a trained agent (PolicyActor) has a model
    if spec is not None:  # its env is its model's (ModelSpec.make_env)
        env = spec.make_env(cfg.data, cfg.split, 1, view)
    else:
        kwargs = {"semantic": True} if semantic else {}
        env = tinav.envs.make_vec(env_id, 1, data=cfg.data, split=cfg.split, width=view, height=view, **kwargs)
    progress = sys.stderr.isatty() if progress is None else progress
    episode, tried, found = episodes[0], 1, None
    if cfg.first_success:
        try:
            episode, tried, found = first_success(env, actor, episodes, cfg.seed, waypoint, progress)
        except BaseException:
            env.close()
            raise
    bar = tqdm(total=cfg.max_frames, desc=f"demo {cfg.agent} ep {episode.episode_id}", unit="frame", disable=not progress, leave=False)
    metrics: dict[str, float] = {}
    renderer = None
    try:
        with VideoOutput(cfg.out, size, cfg.fps, cfg.gif, cfg.png_every, cfg.threads) as video:
            for m in episode_moments(env, actor, episode.episode_id, cfg.seed, waypoint):
                if renderer is None:
                    renderer = EpisodeRenderer(size, env.privileged(), cfg.agent, cfg.split, waypoint, tokenizer, cfg.threads)
                frame = renderer.frame(m)
                repeat = cfg.fps if m.metrics is not None else 1  # hold the last frame a second
                for _ in range(repeat):
                    if cfg.max_frames is not None and video.frames >= cfg.max_frames:
                        break
                    video.write(frame)
                    bar.update()
                if m.metrics is not None:
                    metrics = m.metrics
                if cfg.max_frames is not None and video.frames >= cfg.max_frames:
                    break
            if found is not None and metrics and metrics != found:  # the filmed play must be the one that succeeded; no video else
                raise SystemExit(f"--first-success: episode {episode.episode_id} played differently when filmed; no video written")
    except (ValueError, OSError) as e:
        raise SystemExit(f"error: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    finally:
        bar.close()
        env.close()
    return {
        "out": str(cfg.out),
        "frames": video.frames,
        "seconds": round(video.frames / cfg.fps, 3),
        "size": f"{size[0]}x{size[1]}",
        "encoder": video.encoder,
        "episode": int(episode.episode_id),
        **({"episodes_played_to_find_it": tried} if cfg.first_success else {}),
        "agent": cfg.agent,
        "metrics": metrics,
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    """Parse ``argv`` (default: the command line), render the demo, print a one-line JSON summary (in the error boundary)."""

    def demo(cfg: DemoConfig) -> dict:
        summary = render_demo(cfg)
        print(strict_json(summary))
        return summary

    return cli.run(demo, DemoConfig, argv)


if __name__ == "__main__":
    main()
