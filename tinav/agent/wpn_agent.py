"""Waypoint Models' agent (:mod:`tinav.agent.wpn`): it predicts its own waypoint over the 12 views, in ``tinav/VLNCE-Waypoint-v0``."""

from __future__ import annotations

import math

import numpy as np
import torch

from tinav import timing
from tinav.actions import wrap_angles
from tinav.agent.agents import AgentConfig, CellEncoders, Decision, InstructionCache, WaypointAgent, WaypointRollout
from tinav.agent.oracles import ORACLE_STOP_DISTANCE, schedule_beta
from tinav.agent.wpn import DISTANCES, OFFSET_LIMIT, PANO_ANGLE, WaypointPredictionNet, from_bins, to_bins
from tinav.agent.wpn import STOP as STOP_CHOICE
from tinav.envs.view import Privileged


class WPNAgent(CellEncoders):
    """Waypoint Models' agent (:mod:`tinav.agent.wpn`): the frozen RGB and depth CNNs over the 12 views, and the WPN.

    It acts in ``tinav/VLNCE-Waypoint-v0`` like BG-CMA, but predicts its own waypoint (a view or STOP, a
    distance bin and an offset) instead of choosing among the predictor's candidates. Its oracle
    (:meth:`WPNRollout.oracle`) is the point on the geodesic to the goal at most 2.75 m ahead and in
    straight sight, or STOP within 1.5 m of the goal (BG-CMA's stop rule); the loss is the choice's
    cross-entropy plus, for a view, its distance bin's cross-entropy and the offset's L1 error.
    """

    def __init__(self, cfg: AgentConfig, predictor, spec):
        self._init_encoders(cfg, predictor, spec)
        self.policy = WaypointPredictionNet(
            ablate_instruction=cfg.ablate_instruction, ablate_rgb=cfg.ablate_rgb, ablate_depth=cfg.ablate_depth
        )
        self.policy.to(self.device)
        self.params = (list(self.rgb.parameters()) if cfg.finetune_rgb else []) + list(self.policy.parameters())

    teacher_beta = staticmethod(schedule_beta)
    state_dict = WaypointAgent.state_dict
    load_state_dict = WaypointAgent.load_state_dict
    encode = WaypointAgent.encode

    def rollout(self, n: int, text_feats: dict[int, np.ndarray]) -> WPNRollout:
        """A rollout of ``n`` rows reading instructions from ``text_feats``."""
        return WPNRollout(self, n, text_feats)

    def features(self, obs) -> tuple[torch.Tensor, torch.Tensor]:
        """The frozen encoders' cells of every view: RGB and depth ``(N, 12, P, 128)``."""
        n, v = obs["rgb"].shape[:2]
        r, d = self.cells(obs["rgb"].reshape(n * v, *obs["rgb"].shape[2:]), obs["depth"].reshape(n * v, *obs["depth"].shape[2:]))
        return r.reshape(n, v, *r.shape[1:]), d.reshape(n, v, *d.shape[1:])


class WPNRollout:
    """N WPN agents acting together: the GRU states, the previous waypoint and view, and the last prediction."""

    def __init__(self, agent: WPNAgent, n: int, text_feats: dict[int, np.ndarray]):
        self.agent = agent
        self.state = agent.policy.initial_state(n)
        self.prev_wp = torch.zeros(n, 4)
        self.prev_view = torch.full((n,), -1, dtype=torch.long)
        self.text = InstructionCache(agent.encode, text_feats, n, agent.device)
        self.out: dict[str, torch.Tensor] | None = None
        self.target: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the oracle's (choice, distance bin, offset)

    def decide(self, view: Privileged, obs, info, fresh: np.ndarray) -> Decision:
        """Score the 12 views and STOP for every row, with each view's distance and offset."""
        agent = self.agent
        with timing.section("instruction encoder"):
            c, tmask = self.text(info["episode_id"])
        f = torch.from_numpy(fresh)
        self.prev_view = torch.where(f, torch.full_like(self.prev_view, -1), self.prev_view)
        rgb, depth = agent.features(obs)
        dev = agent.device
        with timing.section("policy forward"):
            self.out, self.state, attn = agent.policy(
                c, tmask.to(dev), rgb, depth, self.prev_wp.to(dev), self.prev_view.to(dev), self.state, (~f).float().to(dev)
            )
        self.target = None
        return Decision(self.out["choice"].cpu(), attn)

    def oracle(self, view: Privileged, rows: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """The oracle's choice per row (``12`` = STOP); its distance bins and offsets are kept for the loss and the move."""
        n = len(rows)
        heading, distance = np.zeros(n), np.zeros(n)
        stop = np.ones(n, dtype=bool)
        for i, r in enumerate(rows):
            field = view.field[r]
            if field is None or view.distance[r] < ORACLE_STOP_DISTANCE:
                continue
            p, pos = field.next_point(view.position[r], lookahead=float(DISTANCES[-1])), view.position[r]
            dx, dz = p[0] - pos[0], p[2] - pos[2]
            # heading 0 looks along -z, positive turns left
            heading[i] = wrap_angles(np.array([math.atan2(-dx, -dz) - float(view.heading[r])]))[0]
            distance[i], stop[i] = math.hypot(dx, dz), False
        view, k, offset = to_bins(heading, distance)
        choice = np.where(stop, STOP_CHOICE, view)
        self.target = (choice, k, offset)
        return choice

    @staticmethod
    def weights(target: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """Every decision weighs alike."""
        return np.ones(len(target))

    def aux_loss(self, decision: Decision, w: torch.Tensor) -> torch.Tensor | float:
        """The oracle's view's distance-bin cross-entropy and offset L1 (in units of the offset's range), ``w``-weighted."""
        choice, k, offset = self.target
        rows = np.flatnonzero(choice != STOP_CHOICE)
        if len(rows) == 0:
            return 0.0
        v = torch.from_numpy(choice[rows])
        r = torch.from_numpy(rows)
        ce = torch.nn.functional.cross_entropy(self.out["distance"][r, v].cpu(), torch.from_numpy(k[rows]), reduction="none")
        l1 = (self.out["offset"][r, v].cpu() - torch.from_numpy(offset[rows]).float()).abs() / OFFSET_LIMIT
        return ((ce + l1) * w[r]).sum() / w.sum().clamp(min=1.0)

    def act(self, choice: np.ndarray) -> dict[str, np.ndarray]:
        """The env actions of the chosen views (``12`` = STOP); remembers the waypoint for the next decision.

        A view moves by its predicted distance bin and offset, or by the oracle's where the oracle was
        asked this decision and the chosen view is its own.
        """
        n = len(choice)
        stop = choice == STOP_CHOICE
        view = np.where(stop, 0, choice)
        out = self.out
        k = out["distance"][np.arange(n), view].argmax(-1).cpu().numpy()
        offset = out["offset"][np.arange(n), view].detach().cpu().numpy().astype(np.float64)
        if self.target is not None:
            t_choice, t_k, t_offset = self.target
            mine = t_choice == choice
            k, offset = np.where(mine, t_k, k), np.where(mine, t_offset, offset)
        heading, distance = from_bins(view, k, offset)
        heading, distance = np.where(stop, 0.0, heading), np.where(stop, 0.0, distance)
        a = view * PANO_ANGLE
        self.prev_wp = torch.from_numpy(np.stack([np.sin(a), np.cos(a), offset, distance], 1) * ~stop[:, None]).float()
        self.prev_view = torch.from_numpy(np.where(stop, -1, view)).long()
        return {"stop": stop.astype(np.int64), "heading": heading.astype(np.float32), "distance": distance.astype(np.float32)}

    @staticmethod
    def explain(decision: Decision, choice: np.ndarray) -> dict:
        """What the demo and the reports show of a decision."""
        return {"choice": choice, "attention": decision.attention}

    idle = staticmethod(WaypointRollout.idle)

    def detach(self) -> None:
        """Cut the graph after an update; the instructions are encoded again at the next decision."""
        self.state = self.state.detach()
        self.text.clear()
