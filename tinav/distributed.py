"""Data-parallel training on CPU or GPU: this process's place in a ``torchrun`` job.

Under ``torchrun --nproc_per_node N`` each rank owns its own vector env and seeds; gradients are
averaged across ranks after every backward (what DDP does; gloo on CPU, nccl on CUDA) and rank 0
evaluates, logs and writes checkpoints.
"""

from __future__ import annotations

import os
from datetime import timedelta

import torch
import torch.distributed as dist


class Dist:
    """This process's place in a ``torchrun`` job (rank 0 of 1 without one).

    Gradients are averaged over ranks after each backward, in one flat ``all_reduce`` (what DDP
    does, without hooking the forward: an update spans many forward calls of several modules).
    """

    def __init__(self, device: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.dist = dist
        self.device = device
        if device == "cuda" and "LOCAL_RANK" in os.environ:
            torch.cuda.set_device(int(os.environ["LOCAL_RANK"]))  # one GPU per rank
        if self.world > 1 and not dist.is_initialized():
            # Long: the other ranks wait while rank 0 pretrains the predictor or evaluates.
            dist.init_process_group("nccl" if device == "cuda" else "gloo", timeout=timedelta(hours=6))

    @property
    def main(self) -> bool:
        return self.rank == 0

    def broadcast(self, params: list) -> None:
        """Give every rank rank 0's parameters."""
        if self.world > 1:
            for p in params:
                self.dist.broadcast(p.data, 0)

    def average_gradients(self, params: list) -> None:
        """Replace each gradient by its mean over ranks (a missing gradient counts as zero)."""
        if self.world == 1:
            return
        for p in params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        flat = torch.cat([p.grad.reshape(-1) for p in params])
        self.dist.all_reduce(flat)
        flat /= self.world
        i = 0
        for p in params:
            p.grad.copy_(flat[i : i + p.numel()].view_as(p))
            i += p.numel()

    def barrier(self) -> None:
        if self.world > 1:
            self.dist.barrier()

    def spread(self, params: list) -> float:
        """The largest difference of a parameter between ranks (0.0: all ranks hold the same weights)."""
        if self.world == 1:
            return 0.0
        flat = torch.cat([p.detach().reshape(-1) for p in params])
        hi, lo = flat.clone(), flat.clone()
        self.dist.all_reduce(hi, op=self.dist.ReduceOp.MAX)
        self.dist.all_reduce(lo, op=self.dist.ReduceOp.MIN)
        return float((hi - lo).abs().max())

    def gather(self, value: float) -> list[float]:
        """``value`` of every rank, in rank order."""
        if self.world == 1:
            return [value]
        out = [torch.zeros(1, dtype=torch.float64, device=self.device) for _ in range(self.world)]
        self.dist.all_gather(out, torch.tensor([value], dtype=torch.float64, device=self.device))
        return [float(x) for x in out]

    def close(self) -> None:
        if self.world > 1 and self.dist.is_initialized():
            self.dist.destroy_process_group()
