"""The low-level agents: CMA and LAW (each with or without the ERG) and SASRA, with VLN-CE's four actions in ``tinav/VLNCE-v0``."""

from __future__ import annotations

import numpy as np
import torch

from tinav import timing
from tinav.actions import STOP
from tinav.agent.agents import AgentConfig, CellEncoders, Decision, ERGPart, InstructionCache, WaypointRollout
from tinav.agent.candidates import Camera
from tinav.agent.cma import CMAPolicy
from tinav.agent.oracles import FollowerOracle, dagger_beta, inflection_weights
from tinav.agent.sasra import SASRAPolicy
from tinav.agent.semmap import SemanticMapper, pixel_labels
from tinav.envs.view import Privileged


class LowLevelAgent(ERGPart, CellEncoders):
    """A low-level agent: the predictor's frozen depth CNN, the RGB CNN and the policy.

    The policy is VLN-CE's CMA (with the ERG for +ERG), or SASRA's over its semantic map.
    """

    def __init__(self, cfg: AgentConfig, predictor, spec, labels: np.ndarray | None = None):
        self._init_encoders(cfg, predictor, spec)
        if spec.with_erg:
            self._init_erg(cfg, labels)
        ablate = {"ablate_instruction": cfg.ablate_instruction, "ablate_rgb": cfg.ablate_rgb, "ablate_depth": cfg.ablate_depth}
        if spec.semantic_map:
            self._init_detector(cfg)
            self.policy = SASRAPolicy(**ablate)
        else:
            self.policy = CMAPolicy(**ablate, object_dim=self.erg.out_dim if spec.with_erg else None)
        self.policy.to(self.device)
        rgb_params = list(self.rgb.parameters()) if cfg.finetune_rgb else []
        self.params = rgb_params + list(self.policy.parameters()) + (list(self.erg.parameters()) if spec.with_erg else [])

    teacher_beta = staticmethod(dagger_beta)

    def state_dict(self) -> dict:
        d = {"rgb": self.rgb.state_dict(), "policy": self.policy.state_dict(), "predictor": self.predictor.state_dict()}
        return {**d, "erg": self.erg.state_dict()} if self.spec.with_erg else d

    def load_state_dict(self, d: dict) -> None:
        self.rgb.load_state_dict(d["rgb"])
        self.policy.load_state_dict(d["policy"])
        self.predictor.load_state_dict(d["predictor"])
        if self.spec.with_erg:
            self.erg.load_state_dict(d["erg"])

    def rollout(self, n: int, text_feats: dict[int, np.ndarray]) -> LowLevelRollout:
        """A rollout of ``n`` rows reading instructions from ``text_feats``."""
        return LowLevelRollout(self, n, text_feats)

    def nodes(self, view: Privileged, rows: np.ndarray, obs) -> np.ndarray:
        """The ERG nodes of each row's current view (heading 0)."""
        scale = view.sensors.max_depth if view.sensors.normalize_depth else 1.0
        return self._nodes(view, rows, lambda i: (obs["semantic"][i][None], obs["depth"][i, ..., 0][None] * scale, np.zeros(1)))

    def semantic_map(self, view: Privileged, rows: np.ndarray, obs, mapper: SemanticMapper, fresh: np.ndarray) -> np.ndarray:
        """SASRA's egocentric maps ``(N, cells, cells)`` uint8 after each row's current view (a map resets where ``fresh``)."""
        scale = view.sensors.max_depth if view.sensors.normalize_depth else 1.0
        out = np.zeros((len(rows), mapper.cells, mapper.cells), np.uint8)
        for i, r in enumerate(rows):
            if view.episode[r] is None:
                continue
            scene = view.scene[r]
            if fresh[i] or mapper.grids[i] is None:
                mapper.reset(i, scene.width, scene.depth)
            sem, depth = obs["semantic"][i], obs["depth"][i, ..., 0] * scale
            labels = pixel_labels(sem, self._detect(view, r, sem[None], depth[None], np.zeros(1)))
            mapper.update(i, depth, labels, view.position[r], float(view.heading[r]))
            out[i] = mapper.egocentric(i, view.position[r], float(view.heading[r]))
        return out

    def encode(self, text, text_mask):
        """Instruction features ``C`` ``(N, M, 256)``: encode once per episode, reuse every step."""
        return self.policy.text(text.to(self.device), text_mask.to(self.device))

    def features(self, obs) -> tuple[torch.Tensor, torch.Tensor]:
        """The frozen encoders' feature-map cells of each row's view: RGB ``(N, P, 128)`` and depth ``(N, P', 128)``.

        What a feature store (``tinav.agent.store``) keeps of a frame; with ``finetune_rgb`` the RGB
        cells carry gradients.
        """
        return self.cells(obs["rgb"], obs["depth"])

    def step(self, obs, c, text_mask, prev_action, state, not_done, nodes=None, semmap=None):
        """Logits ``(N, 4)``, the new state and the attention weights for one step of N agents.

        ``c`` is :meth:`encode`'s output for the rows' instructions; ``nodes`` (+ERG) :meth:`nodes`',
        ``semmap`` (SASRA) :meth:`semantic_map`'s.
        """
        return self.step_features(self.features(obs), c, text_mask, prev_action, state, not_done, nodes, semmap)

    def step_features(self, feats, c, text_mask, prev_action, state, not_done, nodes=None, semmap=None):
        """:meth:`step` from :meth:`features`' ``(rgb, depth)`` cells instead of the observations (a store's frames)."""
        dev = self.device
        r, d = (f.to(dev).float() for f in feats)
        if self.spec.semantic_map:
            m = torch.as_tensor(np.asarray(semmap, np.int64)).to(dev)
            logits, state, attn = self.policy(c, text_mask.to(dev), r, d, prev_action.to(dev), state.to(dev), not_done.to(dev), m)
            return logits.cpu(), state, attn
        with timing.section("ERG (GCN)"):
            erg = self.erg(torch.as_tensor(nodes).to(dev)) if self.spec.with_erg else None
        objects = erg["O"] if erg is not None else None
        logits, state, attn = self.policy(c, text_mask.to(dev), r, d, prev_action.to(dev), state.to(dev), not_done.to(dev), objects)
        if erg is not None:
            attn["erg"] = erg
        return logits.cpu(), state, attn


class LowLevelRollout:
    """N low-level agents acting together: the GRU states, the previous action and the encoded instructions."""

    def __init__(self, agent: LowLevelAgent, n: int, text_feats: dict[int, np.ndarray]):
        self.agent, self.text_feats = agent, text_feats
        self.state = agent.policy.initial_state(n).to(agent.device)
        self.prev = torch.zeros(n, dtype=torch.long)
        self.prev_oracle = np.full(n, -1)
        self.text = InstructionCache(agent.encode, text_feats, n, agent.device)
        self.follow = FollowerOracle(along_path=agent.spec.along_path)
        self.mapper: SemanticMapper | None = None  # SASRA's maps, one per row, made with the env's camera

    def semantic_map(self, view: Privileged, obs, fresh: np.ndarray) -> np.ndarray:
        """SASRA's egocentric maps after this step's views (call once per step: each call adds the views)."""
        if self.mapper is None:
            self.mapper = SemanticMapper(len(fresh), Camera.of(view.sensors))
        with timing.section("detector + semantic map"):
            return self.agent.semantic_map(view, np.arange(len(fresh)), obs, self.mapper, fresh)

    def decide(self, view: Privileged, obs, info, fresh: np.ndarray) -> Decision:
        """Score the four actions for every row (``fresh``: rows at their episode's first step)."""
        agent = self.agent
        with timing.section("detector + ERG nodes"):
            nodes = agent.nodes(view, np.arange(len(fresh)), obs) if agent.spec.with_erg else None
        semmap = self.semantic_map(view, obs, fresh) if agent.spec.semantic_map else None
        return self.decide_features(agent.features(obs), info["episode_id"], fresh, nodes, semmap)

    def decide_features(
        self, feats, episode_ids, fresh: np.ndarray, nodes: np.ndarray | None = None, semmap: np.ndarray | None = None
    ) -> Decision:
        """:meth:`decide` from the encoders' ``(rgb, depth)`` cells (:meth:`LowLevelAgent.features`, or a store's)."""
        # The instruction is encoded when a row's episode changes or an update freed the graph,
        # not at every step (VLN-CE encodes it once per rollout).
        with timing.section("instruction encoder"):
            c, tmask = self.text(episode_ids)
        f = torch.from_numpy(np.asarray(fresh))
        self.prev = torch.where(f, torch.zeros_like(self.prev), self.prev)
        with timing.section("policy forward"):
            logits, self.state, attn = self.agent.step_features(feats, c, tmask, self.prev, self.state, (~f).float(), nodes, semmap)
        return Decision(logits, attn, nodes, features=feats, semmap=semmap)

    def oracle(self, view: Privileged, rows: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """The follower's action per row: to the goal (CMA) or along the reference path (LAW)."""
        return self.follow(view, rows, fresh)

    def weights(self, target: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """VLN-CE's inflection weights: 3.2 where the oracle's action changes or an episode starts, else 1."""
        previous = np.where(fresh, -1, self.prev_oracle)
        self.prev_oracle = target
        return inflection_weights(target, previous)

    aux_loss = staticmethod(WaypointRollout.aux_loss)

    def act(self, choice: np.ndarray) -> np.ndarray:
        """The env actions (the choices themselves); remembers them for the next step."""
        choice = np.asarray(choice)
        self.prev = torch.from_numpy(choice + 1)
        return choice

    @staticmethod
    def explain(decision: Decision, choice: np.ndarray) -> dict:
        """What the demo and the reports show of a step (and SASRA's map)."""
        return {"attention": decision.attention, **({"semmap": decision.semmap} if decision.semmap is not None else {})}

    @staticmethod
    def idle(actions: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Make ``rows`` STOP (rows with no episode left to play)."""
        actions[rows] = STOP
        return actions

    def detach(self) -> None:
        """Cut the graph after an update; the instructions are encoded again at the next step."""
        self.state = self.state.detach()
        self.text.clear()
