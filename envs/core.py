"""The batched simulation core shared by the single and the vector environments.

A :class:`BatchCore` holds N agent rows, each in its own episode and house, and advances them
together: one collision launch for every row that moves and one render launch for every row
that needs an observation. ``tinav/VLNCE-v0`` is a core with one row; its native vector env
is a core with N rows, so both run the very same arithmetic, row by row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tinav import timing
from tinav.actions import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
from tinav.data import Episode, SceneStore, check_episodes, read_split, split_path
from tinav.errors import InputError
from tinav.metrics import EpisodeMetrics
from tinav.nav import building_field, distance_each, distance_field
from tinav.render import Renderer
from tinav.scene import AGENT_RADIUS
from tinav.sim import Mover
from tinav.viz.colors import GOAL_RING, GREEN, RED
from tinav.viz.topdown import topdown_map


@dataclass
class VLNCEConfig:
    """Configuration of the tinav VLN-CE environments.

    Attributes:
        data: dataset folder (the R2R-CE layout: ``{data}/{split}/{split}.json.gz`` and
            ``{data}/scenes``); ignored when ``episodes`` is given.
        split: which split of ``data`` to load.
        width: RGB and semantic sensor width in pixels.
        height: RGB and semantic sensor height in pixels.
        depth_width: depth sensor width (None: ``width``); another size costs a second render launch.
        depth_height: depth sensor height (None: ``height``).
        hfov: horizontal field of view, degrees.
        sensor_height: camera height above the floor, metres.
        max_depth: depth clip, metres.
        normalize_depth: depth in [0, 1] (as habitat) instead of metres.
        rgb: include the RGB sensor.
        depth: include the depth sensor.
        semantic: include the semantic (instance id) sensor.
        heading: include the agent's absolute heading.
        compass: include the heading relative to the episode start.
        oracle_action: in ``tinav/VLNCE-v0``, add an ``oracle_action`` observation: the shortest-path
            follower's next action from the agent's pose (goal radius 0.5 m; STOP without a goal, as on
            the test split), asked afresh at every step, so it answers for any policy (VLN-CE's oracle
            action sensor).
        instruction_length: instruction tokens are 0-padded to this length.
        max_steps: low-level step limit of an episode.
        forward_step: MOVE_FORWARD distance, metres.
        turn_angle: TURN_LEFT/RIGHT angle, degrees.
        agent_radius: footprint radius, metres.
        allow_sliding: slide along obstacles.
        success_distance: success radius for SR/SPL/OSR, metres.
        success_reward: added to the reward on a successful STOP.
        step_measures: Habitat's measures (the VLN-CE metrics, ``path_length``, ``steps_taken``,
            ``collisions``) in ``info`` on every step, so that an outer ``TimeLimit`` loses none;
            ``None``: on for the single env, off for the native vector env (tinav's batched trainer
            and eval read them at an episode's end, where every env kind reports them).
        waypoint_follower: in ``tinav/VLNCE-Waypoint-v0``, execute each move with the point-goal
            follower in ``tinav/VLNCE-v0``'s actions (turns of ``turn_angle``, MOVE_FORWARD, re-aimed at
            the waypoint before each step) instead of turning straight to its heading.
        threads: Taichi threads (None: ``TINAV_THREADS`` or all cores).
    """

    data: Path | None = None
    split: str = "train"
    width: int = 128
    height: int = 128
    depth_width: int | None = None
    depth_height: int | None = None
    hfov: float = 90.0
    sensor_height: float = 1.25
    max_depth: float = 10.0
    normalize_depth: bool = True
    rgb: bool = True
    depth: bool = True
    semantic: bool = False
    heading: bool = False
    compass: bool = False
    oracle_action: bool = False
    instruction_length: int = 200
    max_steps: int = 500
    forward_step: float = 0.25
    turn_angle: float = 15.0
    agent_radius: float = AGENT_RADIUS
    allow_sliding: bool = True
    success_distance: float = 3.0
    success_reward: float = 2.5
    step_measures: bool | None = None
    waypoint_follower: bool = False
    threads: int | None = None

    def check(self, name: str) -> None:
        """Refuse a field of the wrong type or out of range, naming it (an :class:`InputError`)."""
        ints = {"width": 1, "height": 1, "depth_width": 1, "depth_height": 1, "instruction_length": 1, "max_steps": 1, "threads": 1}
        for key, low in ints.items():
            v = getattr(self, key)
            if v is None and key in ("depth_width", "depth_height", "threads"):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise InputError(f"{name}: {key} must be an integer >= {low}, got {v!r}")
        positive = ("sensor_height", "max_depth", "forward_step", "turn_angle", "agent_radius", "success_distance")
        for key in (*positive, "hfov", "success_reward"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise InputError(f"{name}: {key} must be a finite number, got {v!r}")
            if key in positive and v <= 0:
                raise InputError(f"{name}: {key} must be > 0, got {v!r}")
        if not 0.0 < self.hfov < 180.0:
            raise InputError(f"{name}: hfov must be in (0, 180) degrees, got {self.hfov!r}")
        flags = ("normalize_depth", "rgb", "depth", "semantic", "heading", "compass", "oracle_action", "allow_sliding", "waypoint_follower")
        for key in flags:
            if not isinstance(getattr(self, key), (bool, np.bool_)):
                raise InputError(f"{name}: {key} must be True or False, got {getattr(self, key)!r}")


class EpisodeSource:
    """Episodes and their houses: from a dataset split, or from a list built in memory."""

    def __init__(self, config: VLNCEConfig, episodes: list[Episode] | None = None, scenes: SceneStore | None = None):
        source = "episodes"
        if episodes is None:
            if config.data is None:
                raise InputError("VLNCE env: give either episodes=[...] or config.data (a dataset folder)")
            episodes, self.vocab = read_split(config.data, config.split)
            source = str(split_path(config.data, config.split))
            scenes = scenes or SceneStore(Path(config.data) / "scenes")
        else:
            self.vocab = None
            if scenes is None and config.data is not None:
                scenes = SceneStore(Path(config.data) / "scenes")  # the dataset's own house files
        if not episodes:
            raise InputError("VLNCE env: the episode list is empty")
        self.scenes = scenes or SceneStore()
        # Every episode against its house, before any is played: a bad one fails now, by id, not minutes into a run.
        check_episodes(episodes, self.scenes, source, config.agent_radius)
        self.episodes = list(episodes)
        self.by_id = {e.episode_id: i for i, e in enumerate(self.episodes)}
        self.vocab_size = (
            len(self.vocab) if self.vocab is not None else max(1 + max(max(e.instruction_tokens, default=0) for e in self.episodes), 2)
        )

    def pick(self, rng: np.random.Generator, options: dict | None) -> Episode:
        """The episode named in ``options`` (``episode_id`` or ``episode_index``), else a random one."""
        options = options or {}
        if "episode_id" in options:
            k = self.by_id.get(options["episode_id"])
            if k is None:
                raise InputError(f"reset: options['episode_id']={options['episode_id']!r} is not in this split")
            return self.episodes[k]
        if "episode_index" in options:
            k = options["episode_index"]
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
                raise InputError(f"reset: options['episode_index'] must be an integer, got {k!r}")
            if not 0 <= k < len(self.episodes):
                raise InputError(f"reset: options['episode_index']={k} is out of range [0, {len(self.episodes)})")
            return self.episodes[k]
        return self.episodes[int(rng.integers(len(self.episodes)))]


class BatchCore:
    """N agent rows stepped together. See the module docstring."""

    def __init__(self, config: VLNCEConfig, source: EpisodeSource, num_rows: int):
        self.cfg = config
        self.source = source
        self.n = num_rows
        self.renderer = Renderer(config.width, config.height, config.hfov, config.sensor_height, config.max_depth, config.threads)
        dw, dh = config.depth_width or config.width, config.depth_height or config.height
        # Depth at its own resolution needs its own launch; the same size shares the one above.
        self.depth_renderer = None
        if config.depth and (dw, dh) != (config.width, config.height):
            self.depth_renderer = Renderer(dw, dh, config.hfov, config.sensor_height, config.max_depth, config.threads)
        self.mover = Mover(config.agent_radius, config.forward_step, math.radians(config.turn_angle), config.allow_sliding, config.threads)
        self.episode: list[Episode | None] = [None] * num_rows
        self.scene = [None] * num_rows
        self.position = np.zeros((num_rows, 3))
        self.heading = np.zeros(num_rows)
        self.start_heading = np.zeros(num_rows)
        self.steps = np.zeros(num_rows, dtype=np.int64)
        self.collided = np.zeros(num_rows, dtype=bool)
        self.collisions = np.zeros(num_rows, dtype=np.int64)  # forward moves that hit something, this episode
        self.metrics = [None] * num_rows
        self.fields = [None] * num_rows
        self.distance = np.zeros(num_rows)
        self.path: list[list[np.ndarray]] = [[] for _ in range(num_rows)]

    # -----------------------------------------------------------------------------------------
    def begin(self, row: int, episode: Episode) -> None:
        """Put ``row`` at the start of ``episode``, checking the episode against its house."""
        with timing.section("env: episode start (distance field)"):
            self._begin(row, episode)

    def _begin(self, row: int, episode: Episode) -> None:
        scene = self.source.scenes.get(episode.scene_id)
        start = np.asarray(episode.start_position, dtype=np.float64)
        where = f"episode {episode.episode_id} ({episode.scene_id})"
        if not (0.0 <= start[0] <= scene.width and 0.0 <= start[2] <= scene.depth):
            raise InputError(f"{where}: field 'start_position' {start.tolist()} is outside the house")
        slot = self.mover.collider.slot(scene)
        feet = start[None, 1] if scene.multifloor else None  # a building's obstacles depend on the floor
        if not self.mover.collider.is_free(np.array([slot]), start[None, [0, 2]], heights=feet)[0]:
            raise InputError(f"{where}: field 'start_position' {start.tolist()} is inside geometry")
        field = None
        if episode.goal_position is not None:
            goal = np.asarray(episode.goal_position, dtype=np.float64)
            if not (0.0 <= goal[0] <= scene.width and 0.0 <= goal[2] <= scene.depth):
                raise InputError(f"{where}: field 'goals[0].position' {goal.tolist()} is outside the house")
            field = building_field(scene, goal) if scene.multifloor else distance_field(scene, goal, self.cfg.agent_radius)
        # Checked: only now does the row switch to the new episode.
        self.episode[row] = episode
        self.scene[row] = scene
        self.position[row] = start
        self.heading[row] = self.start_heading[row] = episode.start_heading
        self.steps[row] = 0
        self.collided[row] = False
        self.collisions[row] = 0
        self.path[row] = [start.copy()]
        if field is not None:
            self.fields[row] = field
            m = EpisodeMetrics(lambda a, b, f=field: float(f.distance_snapped(a)), self.cfg.success_distance)
            m.reset(start, goal, episode.gt_locations)
            self.metrics[row] = m
            self.distance[row] = float(field.distance(start))
        else:
            self.fields[row] = None
            self.metrics[row] = None
            self.distance[row] = np.nan

    def act(self, rows: np.ndarray, actions: np.ndarray) -> None:
        """Apply low-level actions (no STOP handling) to ``rows``; one collision launch."""
        fwd = rows[actions == MOVE_FORWARD]
        self.collided[rows] = False
        if len(fwd):
            with timing.section("env: move"):
                new, hit = self.mover.forward([self.scene[r] for r in fwd], self.position[fwd], self.heading[fwd])
            self.position[fwd] = new
            self.collided[fwd] = hit
            self.collisions[fwd] += np.asarray(hit, dtype=bool)
        turn = np.where(actions == TURN_LEFT, 1.0, np.where(actions == TURN_RIGHT, -1.0, 0.0))
        turning = turn != 0
        if turning.any():
            self.heading[rows[turning]] = self.mover.turn(self.heading[rows[turning]], turn[turning])
        self.steps[rows] += 1
        self.record_rows(rows)

    def record_rows(self, rows: np.ndarray) -> None:
        """Log every row's position in its path and metrics, and refresh its distance to goal.

        The distance queries of the rows in one house go in one batch (the same floats as one by one).
        """
        goal_rows = [int(r) for r in rows if self.metrics[r] is not None]
        flat = [r for r in goal_rows if not self.scene[r].multifloor]
        d = distance_each([self.fields[r] for r in flat], self.position[flat]) if flat else []
        known = dict(zip(flat, d, strict=True))
        for r in goal_rows:
            if self.scene[r].multifloor:  # a building's field reads the floor from the height
                known[r] = float(self.fields[r].distance(self.position[r]))
        for r in rows:
            self.record_steps(int(r), self.position[r][None], known.get(int(r)))

    def record_steps(self, row: int, positions: np.ndarray, distance: float | None = None) -> None:
        """Log ``row``'s positions after each of several steps (a waypoint move), with one batched distance query.

        The metrics get each step's snapped distance (:meth:`DistanceField.distance_snapped`), the
        row its last distance to goal, as :meth:`record_rows` step by step would give them. ``distance``:
        the field's distance at the one position, already computed (:meth:`record_rows`).
        """
        self.path[row].extend(p.copy() for p in positions)
        if self.metrics[row] is not None:
            field = self.fields[row]
            d = np.atleast_1d(field.distance(positions) if distance is None else distance).astype(np.float64)
            snapped = d.copy()
            lost = ~np.isfinite(d)
            if lost.any():
                snapped[lost] = np.atleast_1d(field.distance_snapped(positions[lost]))
            self.metrics[row].update_many(positions, snapped)
            self.distance[row] = float(d[-1])

    def finish(self, row: int, called_stop: bool) -> dict[str, float]:
        """The episode metrics of ``row``: empty without a goal (the test split), no nDTW without ground truth."""
        if self.metrics[row] is None:
            return {}
        return {k: v for k, v in self.metrics[row].compute(called_stop).items() if not np.isnan(v)}

    def measures(self, row: int, called_stop: bool = False) -> dict:
        """Habitat's measures of ``row`` as they stand now.

        The VLN-CE metrics (:meth:`finish`; ``success`` and ``spl`` count only a STOP), ``path_length``
        (``trajectory_length`` under Habitat's name), ``steps_taken`` (the moves and turns; a STOP is not
        counted, as the step limit does not count it) and ``collisions``
        (``{"count", "is_collision"}``).
        """
        m: dict = dict(self.finish(row, called_stop))
        if "trajectory_length" in m:
            m["path_length"] = m["trajectory_length"]
        m["steps_taken"] = int(self.steps[row])
        m["collisions"] = {"count": int(self.collisions[row]), "is_collision": bool(self.collided[row])}
        return m

    # -----------------------------------------------------------------------------------------
    def sensors(self, rows: np.ndarray, heading_offsets: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Render ``rows`` (each repeated for every offset in ``heading_offsets``) in one launch."""
        if heading_offsets is None:
            pos, head, scenes = self.position[rows], self.heading[rows], [self.scene[r] for r in rows]
        else:
            k = len(heading_offsets)
            pos = np.repeat(self.position[rows], k, axis=0)
            head = (self.heading[rows][:, None] + heading_offsets[None, :]).reshape(-1)
            scenes = [self.scene[r] for r in rows for _ in range(k)]
        cfg = self.cfg
        with timing.section("env: render"):
            out = self.renderer.render(scenes, pos, head, rgb=cfg.rgb)
            if self.depth_renderer is not None:
                out["depth"] = self.depth_renderer.render(scenes, pos, head, rgb=False)["depth"]
        obs = {}
        if cfg.rgb:
            obs["rgb"] = out["rgb"]
        if cfg.depth:
            d = out["depth"][..., None]
            obs["depth"] = d / cfg.max_depth if cfg.normalize_depth else d
        if cfg.semantic:
            obs["semantic"] = out["semantic"]
        return obs

    def instruction(self, row: int) -> np.ndarray:
        toks = np.zeros(self.cfg.instruction_length, dtype=np.int64)
        t = self.episode[row].instruction_tokens[: self.cfg.instruction_length]
        toks[: len(t)] = t
        return toks

    def info(self, row: int) -> dict:
        e = self.episode[row]
        return {
            "episode_id": e.episode_id,
            "scene_id": e.scene_id,
            "position": self.position[row].copy(),
            "heading": float(self.heading[row]),
            "collided": bool(self.collided[row]),
            "distance_to_goal": float(self.distance[row]),
            "instruction_text": e.instruction_text,
        }

    def topdown(self, row: int, pixels_per_meter: float = 40.0) -> np.ndarray:
        """Top-down map of ``row``'s house with its reference path, goal radius and trajectory."""
        e = self.episode[row]
        paths = []
        if e.reference_path is not None:
            paths.append((e.reference_path, GREEN, True))
        paths.append((np.stack(self.path[row]), RED))
        points = [] if e.goal_position is None else [(e.goal_position, GOAL_RING, self.cfg.success_distance)]
        return topdown_map(self.scene[row], pixels_per_meter, paths=paths, points=points, agent=(self.position[row], self.heading[row]))
