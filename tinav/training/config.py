"""The options of a training run (``python -m tinav.train``), and its ``config.yaml``.

:class:`TrainConfig` is the CLI (tyro reads its fields and their docstrings); the model and the
preset fill in the derived sizes right after parsing. :func:`config_yaml` writes a run's options, and
:func:`config_defaults` reads them back for ``--config``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, Literal

from tinav import cli
from tinav.agent.agents import AgentConfig
from tinav.agent.erg import ERGDesign
from tinav.agent.registry import ERG_DESIGN_MODELS, ModelName, Preset, StorePreset, model_spec
from tinav.errors import InputError


@dataclass
class TrainConfig:
    """Imitation learning of a VLN-CE agent in tinav.

    ``--config FILE`` (a run folder's ``config.yaml``) sets every option; flags given beside it override them.
    """

    data: Path
    """Dataset folder (``python -m tinav.data generate``)."""
    out: Path
    """Run folder: checkpoints, ``log.jsonl``, ``curve.png``, ``config.yaml``, ``tensorboard/``."""
    model: ModelName = "bg-cma"
    """Which agent: VLN-CE's low-level CMA, LAW (CMA with a reference-path oracle), either with the ERG,
    BG-CMA over predicted waypoints, or Graph-CMA (BG-CMA with the ERG)."""
    preset: Literal["default", "demo", "quick"] = "default"
    """Run size (``demo``: a few minutes, for ``make demo``; ``quick``: a smoke run of seconds)."""
    seed: Annotated[int, cli.at_least(0)] = 0
    """Seed of everything."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device."""
    view_size: Annotated[int, cli.at_least(16, 512)] = 64
    """Panorama view size in pixels (16 to 512)."""
    max_candidates: Annotated[int, cli.at_least(1)] = 5
    """Candidate waypoints kept by NMS (the Graph-CMA paper: 6)."""
    lr: Annotated[float | None, cli.above(0.0)] = None
    """Learning rate; default: the model's (1e-3 with AdamW for the waypoint models, BG-CMA's optimizer; 2.5e-4 with
    Adam for the low-level ones, VLN-CE's)."""
    lr_schedule: Literal["constant", "cosine"] | None = None
    """Learning rate over the run: constant, or a cosine from ``--lr`` down to a tenth of it at the last update (set
    before each update from the epoch and the step, so ``--resume`` continues it exactly); default: the model's
    (cosine for the waypoint models, constant for the low-level ones)."""
    chunk: Annotated[int | None, cli.at_least(1)] = None
    """Steps per update (truncated backpropagation through time); default: the model's (10 waypoint, 25 low-level)."""
    predictor: Path | None = None
    """Pretrained waypoint predictor (``python -m tinav.agent.pretrain``); None: pretrain it first."""
    rgb_encoder: Path | None = None
    """Pretrained RGB encoder (``python -m tinav.agent.pretrain_rgb``), frozen; None: pretrain one into the run folder
    first (with ``--finetune-rgb``, None trains the RGB CNN from scratch)."""
    finetune_rgb: bool = False
    """Train the RGB CNN with the policy (the ablation of the frozen, pretrained encoder)."""
    ablate_instruction: bool = False
    """Train without the instruction."""
    ablate_rgb: bool = False
    """Train without RGB."""
    ablate_depth: bool = False
    """Train without depth features in the policy."""
    detector: Literal["semantic", "oracle"] = "semantic"
    """Graph-CMA's detector: the noisy one built from the semantic sensor, or the noiseless oracle."""
    lambda_g: Annotated[float, cli.at_least(0.0)] = 1.0
    """Weight of Graph-CMA's consistency loss L_G (0: without L_G)."""
    tau: Annotated[float, cli.above(0.0)] = 0.1
    """Temperature of L_G."""
    label_embedding: bool = True
    """Graph-CMA's ``O = ReLU(Z · D_lab)`` with MiniLM label embeddings (False: one-hot ``D_lab``)."""
    erg_anchor: bool | None = None
    """Graph-CMA's ERG: ``Z ← Z + diag(q)``, each row of ``O`` anchored on its category's label (default: on)."""
    erg_labels: Literal["sentence", "centred"] | None = None
    """Graph-CMA's label embeddings ``D_lab``: MiniLM's, or the same less their mean row (default: centred)."""
    erg_mask: bool | None = None
    """Graph-CMA's object attentions over the detected categories only (default: on)."""
    erg_lg_on: Literal["hidden", "objects"] | None = None
    """What L_G's edge features are made of: the GCN's last hidden layer, or ``O`` (default: objects)."""
    erg_scale: Literal["scaled", "paper"] | None = None
    """Graph-CMA's object attention scores: unscaled as in the paper, or divided by √d (default: paper).
    The ``erg_*`` options are graph-cma's and graph-cma+'s (tinav.agent.erg.ERGDesign); ``legacy`` runs set
    --erg-anchor False --erg-labels sentence --erg-mask False --erg-lg-on hidden --erg-scale scaled."""
    grounding_loss: Annotated[float, cli.at_least(0.0)] = 0.0
    """Weight of an auxiliary loss ``-log Σ w_u`` over the categories the instruction names and the detector sees, ``w``
    being ``Ô``'s text-keyed attention (``tinav.agent.erg.grounding_loss``, as the grounding probe trains): beyond the
    paper, for ``graph-cma`` and ``graph-cma+`` with the ERG's mask on; 0 (the default) leaves it out."""
    loop: Literal["store", "online"] | None = None
    """How the model trains: over a feature store (``store``: the low-level models' default, VLN-CE's recipe: frames
    collected once with the frozen encoders, trained over for many epochs, teacher forcing then DAgger), or ``online``
    (every step rendered and encoded during training; the waypoint models' only loop)."""
    store: Path | None = None
    """The feature store (default: ``out/store``). A store another run collected is reused when its encoders, oracle,
    views and detector match (a one-line error names the field that does not)."""
    store_dtype: Literal["float16", "float32"] = "float16"
    """Precision of the store's RGB, depth and ERG features (float16 halves the store; the labels are exact)."""
    resume: bool = False
    """Continue from ``out/last.pt``."""
    epochs: Annotated[int | None, cli.at_least(1)] = None
    """Override the preset's number of epochs."""
    threads: Annotated[int | None, cli.at_least(1)] = None
    """Taichi and torch threads (default: every core)."""
    tensorboard: bool = True
    """Mirror the log's scalars to TensorBoard event files in ``out/tensorboard`` (with the ``tensorboard`` extra;
    without it, one note and no events)."""
    sizes: Preset = field(init=False)
    store_sizes: StorePreset | None = field(init=False)

    def __post_init__(self) -> None:
        """Derive the run sizes and the update length from the model and the preset."""
        spec = model_spec(self.model)
        self.sizes = spec.presets[self.preset]
        if self.loop is None:
            self.loop = "store" if spec.store_presets else "online"
        self.store_sizes = spec.store_presets[self.preset] if spec.store_presets and self.loop == "store" else None
        if self.store_sizes is not None:
            # The shared parts (the envs, the evaluation, the epochs) read the store's sizes.
            st = self.store_sizes
            self.sizes = Preset(
                epochs=st.epochs, steps_per_epoch=0, num_envs=st.num_envs, eval_episodes=st.eval_episodes, eval_max_steps=st.eval_max_steps
            )
        if self.chunk is None:
            self.chunk = spec.chunk
        if self.lr is None:
            self.lr = spec.lr
        if self.lr_schedule is None:
            self.lr_schedule = spec.lr_schedule
        if self.epochs is not None:
            self.sizes = replace(self.sizes, epochs=self.epochs)
        # The ERG's design: graph-cma's defaults are ERGDesign's; the other models' ERG (if any) is the legacy one.
        fixed = self.model in ERG_DESIGN_MODELS
        design = ERGDesign() if fixed else ERGDesign.legacy()
        for key, value in design.as_dict().items():
            name = f"erg_{key}"
            if getattr(self, name) is None:
                setattr(self, name, value)
            elif not fixed and getattr(self, name) != value:  # (the legacy value itself: a config copied by replace)
                raise SystemExit(f"--{name.replace('_', '-')}: only {' and '.join(ERG_DESIGN_MODELS)} take the ERG's design options")
        if self.grounding_loss and not (fixed and self.erg_mask):
            who = "with --erg-mask True" if fixed else f"for {' and '.join(ERG_DESIGN_MODELS)}"
            raise SystemExit(f"--grounding-loss: only {who} (it needs Ô over the detected categories)")

    def agent_config(self) -> AgentConfig:
        """The agent options of this run."""
        return AgentConfig.from_dict(asdict(self))


# What a resumed run must share with its checkpoint to continue it exactly.
RESUME_KEYS = (
    "model", "preset", "seed", "view_size", "max_candidates", "lr", "chunk", "ablate_instruction", "ablate_rgb", "ablate_depth",
    "detector", "lambda_g", "tau", "label_embedding", "finetune_rgb", "loop", "store_dtype", "lr_schedule",
    "erg_anchor", "erg_labels", "erg_mask", "erg_lg_on", "erg_scale", "grounding_loss",
)  # fmt: skip


def options() -> list[str]:
    """The options a config file holds: every flag but ``--resume`` (a file starts a run; ``--resume`` continues one)."""
    return [f.name for f in fields(TrainConfig) if f.init and f.name != "resume"]


def config_yaml(cfg: TrainConfig) -> str:
    """The run's options as YAML: ``python -m tinav.train --config out/config.yaml`` starts the same run again."""
    import yaml  # lazy: only training runs and --config read YAML

    values = {k: (str(v) if isinstance(v, Path) else v) for k, v in ((k, getattr(cfg, k)) for k in options())}
    return "# tinav.train options; python -m tinav.train --config THIS_FILE [--flag value ...] starts the run again\n" + yaml.safe_dump(
        values, sort_keys=False
    )


def config_defaults(argv: list[str]) -> tuple[TrainConfig | None, list[str]]:
    """``--config FILE`` in ``argv``: the options it holds as defaults (the other flags override them), and the rest of argv."""
    if "--config" not in argv:
        return None, argv
    k = argv.index("--config")
    if k + 1 >= len(argv) or argv[k + 1].startswith("--"):
        raise InputError("--config: expected a YAML file (a run folder's config.yaml)")
    path, rest = Path(argv[k + 1]), argv[:k] + argv[k + 2 :]
    import yaml  # lazy: only training runs and --config read YAML

    try:
        values = yaml.safe_load(path.read_text())
    except OSError as e:
        raise InputError(f"--config {path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise InputError(f"--config {path}: not YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(values, dict):
        raise InputError(f"--config {path}: expected a mapping of train options, got {type(values).__name__}")
    known = options()
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise InputError(f"--config {path}: field {unknown[0]!r} is not a train option")
    paths = {"data", "out", "predictor", "rgb_encoder", "store"}
    values = {k: (Path(v) if k in paths and isinstance(v, str) else v) for k, v in values.items()}
    try:
        return TrainConfig(**values), rest
    except (TypeError, ValueError, KeyError) as e:
        raise InputError(f"--config {path}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None


def config_dict(cfg: TrainConfig) -> dict:
    """The run's options as plain values (paths as strings): what a checkpoint records."""
    d = asdict(cfg)
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}
