"""The models tinav trains, by name: the one place that knows which family a model belongs to.

A :class:`ModelSpec` says everything the trainer, the evaluator, the demo and the reports need
to know about a model: its action level (and so its env), whether it carries the ERG, which
oracle teaches it, its run sizes and how it is built. Adding a model is one entry in
:data:`MODELS` plus its agent class in :mod:`tinav.agent.agents`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from tinav.agent.agents import AgentConfig, GraphAgent, GraphPlusAgent, WaypointAgent
from tinav.agent.lowlevel import LowLevelAgent
from tinav.agent.wpn_agent import WPNAgent
from tinav.envs import VLNCEConfig, make_vec
from tinav.envs.waypoint import MAX_DECISIONS

LOW_LEVEL_ENV = "tinav/VLNCE-v0"
WAYPOINT_ENV = "tinav/VLNCE-Waypoint-v0"
MAX_LOW_LEVEL_STEPS = VLNCEConfig.max_steps  # VLN-CE's episode cap (500), the env's default


@dataclass(frozen=True)
class Preset:
    """Sizes of a training run."""

    epochs: int
    steps_per_epoch: int
    num_envs: int
    eval_episodes: int
    eval_max_steps: int | None = None
    """The selection evaluation's step cap (None: the env's, 500 low-level steps; see ``_QUICK_EVAL_STEPS``)."""


_WAYPOINT_PRESETS = {
    "quick": Preset(epochs=2, steps_per_epoch=6, num_envs=2, eval_episodes=4),
    "demo": Preset(epochs=3, steps_per_epoch=150, num_envs=8, eval_episodes=24),
    # BG-CMA's batch of 16 and AdamW (at 1e-3: see _WAYPOINT); the selection SR is read on 500 episodes.
    "default": Preset(epochs=20, steps_per_epoch=800, num_envs=16, eval_episodes=500),
}


@dataclass(frozen=True)
class StorePreset:
    """Sizes of a low-level run over a feature store (``tinav.agent.store``), VLN-CE's recipe.

    Teacher forcing: ``episodes`` train episodes (None: all) are collected once with the oracle
    acting, then trained over for ``tf_epochs`` epochs. Then ``iterations`` DAgger iterations each
    collect ``dagger_episodes`` more with ``β = p^iteration`` and train ``dagger_epochs`` epochs over
    the whole store.
    """

    episodes: int | None
    tf_epochs: int
    iterations: int
    dagger_episodes: int
    dagger_epochs: int
    lanes: int
    """Episodes trained side by side (the batch of a store epoch)."""
    num_envs: int
    """Envs of the collection and of the evaluation."""
    eval_episodes: int
    p: float = 0.5
    """DAgger's mixture base (VLN-CE: 0.75 in cma_da.yaml, DAgger from scratch; 0.5 in cma_pm_da_aug_tune.yaml, fine-tuning)."""
    eval_max_steps: int | None = None
    """The selection evaluation's step cap (None: the env's 500)."""

    @property
    def epochs(self) -> int:
        return self.tf_epochs + self.iterations * self.dagger_epochs

    def round_of(self, epoch: int) -> int:
        """The store round whose frames epoch ``epoch`` (from 0) first trains over (0: teacher forcing)."""
        if epoch < self.tf_epochs or self.dagger_epochs == 0:
            return 0
        return min(1 + (epoch - self.tf_epochs) // self.dagger_epochs, self.iterations)

    def beta(self, round_: int) -> float:
        """The probability that the oracle acts in round ``round_``'s collection."""
        return self.p**round_


# The quick presets' selection evaluation stops a low-level episode after this many steps, not 500: their
# policies are all but untrained and never stop, so a 500-step episode was half of a quick run's time (the
# smoke and resume tests'), and tells nothing more about the code than 100 steps do.
_QUICK_EVAL_STEPS = 100
_STORE_PRESETS = {
    # An untrained policy seldom stops, so the quick preset's DAgger round lets the oracle act 90 % of the time: its
    # episodes then end near the oracle's length instead of at the step cap.
    "quick": StorePreset(
        episodes=3,
        tf_epochs=1,
        iterations=1,
        dagger_episodes=2,
        dagger_epochs=1,
        lanes=2,
        num_envs=2,
        eval_episodes=2,
        p=0.9,
        eval_max_steps=_QUICK_EVAL_STEPS,
    ),
    "demo": StorePreset(
        episodes=200, tf_epochs=3, iterations=1, dagger_episodes=100, dagger_epochs=1, lanes=8, num_envs=8, eval_episodes=12
    ),
    # 2,500 teacher-forced episodes (about 163,000 frames) trained 4 epochs, then six DAgger iterations of 800
    # episodes with beta = 0.75^iteration (VLN-CE's cma_da.yaml, DAgger from scratch: p 0.75, 10 iterations),
    # each followed by an epoch over the whole store. (Four iterations until cma's selection SR was seen to be
    # still rising at the fourth; a run of four is this preset's first 8 epochs, exactly.) The base 0.5 (VLN-CE's
    # fine-tuning recipe, cma_pm_da_aug_tune.yaml, which starts from a converged model) collapsed cma at its third
    # iteration (beta 0.125) into turning in place; base 0.75 does the same at its sixth (beta 0.18), after its
    # best epoch at the fifth. On r2r with --threads 1, two runs side by side, cma's epochs ran 111 minutes (README,
    # "Training the low-level agents over a feature store").
    "default": StorePreset(
        episodes=2500,
        tf_epochs=4,
        iterations=6,
        dagger_episodes=800,
        dagger_epochs=1,
        lanes=32,
        num_envs=8,
        eval_episodes=100,
        p=0.75,
    ),
}
# SASRA's frame costs about 4x cma's to train over the store (its map transformer; ``tinav.bench train --models
# sasra cma``, one run, 2 threads: 183 against 787 frames/s, results/bench/train_baselines_r2r.json), so its default
# run collects a third of cma's episodes and runs four DAgger iterations of 300, to fit about 2 hours on 2 cores
# side by side with another run (four iterations: two were not enough for its curve to level off).
_SASRA_STORE_PRESETS = {
    **_STORE_PRESETS,
    "default": replace(_STORE_PRESETS["default"], episodes=800, tf_epochs=3, iterations=4, dagger_episodes=300),
}
# Low-level episodes are ~10x longer in steps than waypoint ones (the online loop's sizes, ``--loop online``).
_LOW_LEVEL_PRESETS = {
    "quick": Preset(epochs=2, steps_per_epoch=12, num_envs=2, eval_episodes=2, eval_max_steps=_QUICK_EVAL_STEPS),
    "demo": Preset(epochs=2, steps_per_epoch=400, num_envs=8, eval_episodes=12),
    "default": Preset(epochs=10, steps_per_epoch=2500, num_envs=8, eval_episodes=100),
}


@dataclass(frozen=True)
class ModelSpec:
    """What tinav knows about one model.

    Attributes:
        name: the ``--model`` name.
        summary: one line for ``--help`` and the README.
        level: ``"low"`` (VLN-CE's four actions in ``tinav/VLNCE-v0``) or ``"waypoint"`` (BG-CMA's
            candidate waypoints in ``tinav/VLNCE-Waypoint-v0``).
        with_erg: the agent detects objects and carries Graph-CMA's ERG (its env renders semantics).
        along_path: the low-level oracle follows the reference path's nodes (LAW), not the geodesic.
        factory: builds the agent from an :class:`AgentConfig`, the waypoint predictor and the spec.
        presets: run sizes by preset name.
        chunk: steps per update (truncated backpropagation through time).
        erg_of: for a +ERG model, the model it adds the ERG to (the pairs of the paper's Table 3).
        semantic_map: the agent builds SASRA's top-down semantic map (its env renders semantics).
        lr: the default learning rate.
        lr_schedule: the default learning-rate schedule (``tinav.train``'s ``--lr-schedule``).
        optimizer: ``"adamw"`` (BG-CMA's recipe) or ``"adam"`` (VLN-CE's).
        store_presets: run sizes over a feature store, by preset name (low-level models; None: the
            model trains online only).
    """

    name: str
    summary: str
    level: Literal["low", "waypoint"]
    with_erg: bool
    factory: Callable
    presets: dict[str, Preset]
    chunk: int
    lr: float
    optimizer: Literal["adam", "adamw"]
    lr_schedule: Literal["constant", "cosine"] = "constant"
    along_path: bool = False
    erg_of: str | None = None
    store_presets: dict[str, StorePreset] | None = None
    semantic_map: bool = False

    @property
    def semantic(self) -> bool:
        """Whether the model's env renders the semantic sensor (its detector's input)."""
        return self.with_erg or self.semantic_map

    @property
    def env_id(self) -> str:
        """The gymnasium id the model acts in."""
        return WAYPOINT_ENV if self.level == "waypoint" else LOW_LEVEL_ENV

    @property
    def step_cap(self) -> int:
        """The most actions of one episode: 20 waypoint decisions, or 500 low-level steps."""
        return MAX_DECISIONS if self.level == "waypoint" else MAX_LOW_LEVEL_STEPS

    def make_env(
        self,
        data: Path,
        split: str,
        num_envs: int,
        view_size: int,
        threads: int | None = None,
        max_steps: int | None = None,
        **options,
    ):
        """The native vector env this model acts in, with the semantic sensor for the models that detect objects.

        The one way an agent's env is built (train, eval, demo). ``max_steps`` (low-level models only)
        replaces the env's 500-step episode cap; ``options`` are further env options (``waypoint_follower``).
        """
        if max_steps is not None and self.level != "low":
            raise ValueError(f"max_steps: {self.name} acts in {self.env_id}, whose cap is its {MAX_DECISIONS} decisions")
        cap = {} if max_steps is None else {"max_steps": max_steps}
        return make_vec(
            self.env_id,
            num_envs,
            data=data,
            split=split,
            width=view_size,
            height=view_size,
            threads=threads,
            semantic=self.semantic,
            **cap,
            **options,
        )

    def build(self, cfg: AgentConfig, predictor):
        """The agent of this model, with ``predictor`` as its frozen waypoint predictor and depth encoder."""
        return self.factory(cfg, predictor, self)


# VLN-CE's cma.yaml: Adam at 2.5e-4; BG-CMA's run_CMA.yaml: AdamW at 1e-4 over about 34,000 updates. The waypoint
# models' `default` run fits 1,600 updates (20 epochs x 800 steps / 10 steps an update), and at 1e-4 BG-CMA did not
# learn to read the instruction on benchmark v2: trained without it, it fitted its teacher as well (loss 1.551
# against 1.539 at epoch 4) and the selection SR stayed at 0.01-0.07. At 1e-3, the same run with the instruction
# reached 0.23 by epoch 7, and without it 0.01-0.04 (results/diagnostics/r2r_v2_lr/, README "Training the waypoint
# agents"). So the waypoint models train at 1e-3.
_LOW = {
    "level": "low",
    "factory": LowLevelAgent,
    "presets": _LOW_LEVEL_PRESETS,
    "chunk": 25,
    "lr": 2.5e-4,
    "optimizer": "adam",
    "store_presets": _STORE_PRESETS,
}
# The cosine from 1e-3 to 1e-4 was chosen on val_select against the constant 1e-3, on BG-CMA alone: best SPL 0.217
# against 0.203, and moves of the SR of at most 3.8 points between the last third's epochs, against 16 (README,
# "Training the waypoint agents").
# Waypoint Models share the waypoint recipe, the schedule included: one recipe for every waypoint-level model of
# Table 1, as the lr before it.
_WAYPOINT = {"level": "waypoint", "presets": _WAYPOINT_PRESETS, "chunk": 10, "lr": 1e-3, "optimizer": "adamw", "lr_schedule": "cosine"}
MODELS: dict[str, ModelSpec] = {
    s.name: s
    for s in (
        ModelSpec("cma", "VLN-CE's low-level CMA, taught by the shortest-path follower", with_erg=False, **_LOW),
        ModelSpec("law", "LAW: CMA taught along the reference path", with_erg=False, along_path=True, **_LOW),
        ModelSpec("cma+erg", "CMA with Graph-CMA's ERG of the current view", with_erg=True, erg_of="cma", **_LOW),
        ModelSpec("law+erg", "LAW with the ERG", with_erg=True, along_path=True, erg_of="law", **_LOW),
        ModelSpec(
            "sasra",
            "SASRA: a top-down semantic map keyed by the instruction, and a recurrent decoder",
            with_erg=False,
            semantic_map=True,
            **{**_LOW, "store_presets": _SASRA_STORE_PRESETS},
        ),
        ModelSpec("bg-cma", "BG-CMA: CMA over the predicted waypoints", with_erg=False, factory=WaypointAgent, **_WAYPOINT),
        ModelSpec("graph-cma", "Graph-CMA: BG-CMA with the ERG and L_G", with_erg=True, factory=GraphAgent, erg_of="bg-cma", **_WAYPOINT),
        ModelSpec(
            "graph-cma+",
            "Graph-CMA whose candidates add their own views' objects, keyed by the instruction (beyond the paper)",
            with_erg=True,
            factory=GraphPlusAgent,
            **_WAYPOINT,
        ),
        ModelSpec("waypoint-models", "Waypoint Models: WPN predicts its own waypoint", with_erg=False, factory=WPNAgent, **_WAYPOINT),
    )
}
ModelName = Literal[tuple(MODELS)]  # --model's choices: the registry's names, spelled once above
ERG_DESIGN_MODELS = ("graph-cma", "graph-cma+")
"""The models whose ERG takes :class:`tinav.agent.erg.ERGDesign`'s options (the low-level +ERG models keep the legacy one)."""


def model_spec(name: str) -> ModelSpec:
    """The spec of model ``name``; a one-line ``SystemExit`` naming the known models otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise SystemExit(f"model {name!r}: unknown (known: {', '.join(MODELS)})") from None
