"""Saving and loading what training writes: agent checkpoints and the waypoint predictor.

A training checkpoint is plain data, read with ``weights_only=True``::

    {"agent": {module name: state dict}, "optimizer": state dict, "epoch": int, "best_spl": float,
     "config": the run's options as JSON-able values, "world_size": int, "checksum": str}

``checksum`` is the SHA-256 of every tensor under ``agent`` and ``optimizer`` (:func:`tensor_checksum`),
checked at load: a file whose weights changed after it was written (flipped bits, a bad copy) is
refused with one line naming it, where it would otherwise evaluate silently to nonsense.
Checkpoints written before the agent package was reorganised, or before the checksum, have the
same layout and load (without the check).
A predictor file is ``{"model": state dict, "config": {...}}`` (``python -m tinav.agent.pretrain``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import torch

from tinav.agent.agents import AgentConfig
from tinav.agent.encoders import WaypointPredictor
from tinav.agent.registry import model_spec
from tinav.errors import InputError
from tinav.io import atomic_torch_save, torch_load

CHECKPOINT = "a tinav training checkpoint"
PREDICTOR = "a waypoint predictor checkpoint (python -m tinav.agent.pretrain)"


def check_finite(path: Path, state, prefix: str) -> None:
    """Refuse weights holding NaN or inf (a diverged run): they would evaluate silently to nonsense.

    Raises:
        InputError: one line naming ``path`` and the first such tensor (``prefix.name``).
    """
    if isinstance(state, dict):
        for k, v in state.items():
            check_finite(path, v, f"{prefix}.{k}")
    elif isinstance(state, torch.Tensor) and state.is_floating_point() and not bool(torch.isfinite(state).all()):
        what = "NaN" if bool(torch.isnan(state).any()) else "inf"
        raise InputError(f"{path}: tensor '{prefix}' holds {what} values (a diverged run?); refusing these weights")


def tensor_checksum(*states) -> str:
    """The hex SHA-256 of every tensor in ``states`` (nested dicts, lists and tuples): its place, dtype, shape and bytes.

    Dict keys are visited in sorted order, so the sum does not depend on insertion order; the
    tensors are hashed as stored (on the CPU, contiguous), so it is exact, not approximate.
    """
    h = hashlib.sha256()

    def visit(x, where: str) -> None:
        if isinstance(x, dict):
            for k in sorted(x, key=str):
                visit(x[k], f"{where}.{k}")
        elif isinstance(x, list | tuple):
            for i, v in enumerate(x):
                visit(v, f"{where}[{i}]")
        elif isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous()
            h.update(f"{where}|{t.dtype}|{tuple(t.shape)}|".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")

    for i, s in enumerate(states):
        visit(s, str(i))
    return h.hexdigest()


def read_checkpoint(path: Path, device: str = "cpu") -> dict:
    """The checkpoint's dict, checked for its entries, its checksum and finite weights; a one-line error naming ``path`` otherwise."""
    ck = torch_load(path, CHECKPOINT, device)
    if not isinstance(ck, dict) or not isinstance(ck.get("agent"), dict) or not isinstance(ck.get("config"), dict):
        raise SystemExit(f"{path}: not {CHECKPOINT} (no 'agent' and 'config' entries)")
    if "model" not in ck["config"]:
        raise SystemExit(f"{path}: not {CHECKPOINT} (field 'config.model' is missing)")
    if "checksum" in ck and ck["checksum"] != tensor_checksum(ck["agent"], ck.get("optimizer")):
        raise InputError(f"{path}: its tensors do not match the checksum written with them (a corrupted file?); refusing these weights")
    check_finite(path, ck["agent"], "agent")
    return ck


def load_agent(path: Path, device: str = "cpu"):
    """The agent of a training checkpoint and its :class:`AgentConfig`; a one-line ``SystemExit`` if it is not one."""
    ck = read_checkpoint(path, device)
    spec = model_spec(ck["config"]["model"])
    cfg = AgentConfig.from_dict({**ck["config"], "device": device})
    try:
        agent = spec.build(cfg, WaypointPredictor.from_state(ck["agent"]["predictor"]))
        agent.load_state_dict(ck["agent"])
    except (KeyError, RuntimeError, ValueError) as e:
        first = str(e).splitlines()[0] if str(e) else ""
        raise SystemExit(f"{path}: its weights do not fit model {spec.name!r} ({type(e).__name__}: {first[:200]})") from None
    return agent, cfg


def save_checkpoint(path: Path, agent, optimizer, epoch: int, best_spl: float, config: dict, world_size: int = 1) -> None:
    """Write a training checkpoint atomically, with the checksum of its tensors."""
    state, opt = agent.state_dict(), optimizer.state_dict()
    atomic_torch_save(
        {
            "agent": state,
            "optimizer": opt,
            "epoch": epoch,
            "best_spl": best_spl,
            "config": config,
            "world_size": world_size,
            "checksum": tensor_checksum(state, opt),
        },
        path,
    )


def load_predictor(path: Path, device: str = "cpu") -> tuple[WaypointPredictor, dict]:
    """A pretrained waypoint predictor, in eval mode, and its training config (``view_size`` among it).

    Raises:
        SystemExit: one line naming ``path``, if it is not a predictor file.
        InputError: one line naming ``path`` and the tensor, if a weight is NaN or inf.
    """
    state = torch_load(path, PREDICTOR, device)
    if isinstance(state, dict):
        check_finite(path, state.get("model"), "model")
    try:
        model = WaypointPredictor.from_state(state["model"])
    except (KeyError, TypeError, RuntimeError, AttributeError, IndexError) as e:
        raise SystemExit(f"{path}: not {PREDICTOR} ({type(e).__name__})") from None
    config = state.get("config", {})
    return model.eval(), config if isinstance(config, dict) else {}
