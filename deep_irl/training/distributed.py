"""Data-parallel training over maps with torch.distributed (``torchrun``).

Each process plans its share of every batch's maps and DistributedDataParallel all-reduces
(averages) the gradients, so with equal shares the update equals the single-process update on
the whole batch. gloo on CPU, nccl on CUDA. Rank 0 alone writes logs, checkpoints and metrics.

    torchrun --nproc_per_node=2 -m deep_irl.app.train hydra.run.dir=outputs/ddp
    torchrun --no-python --nproc_per_node=2 deep-irl-train hydra.run.dir=outputs/ddp

Pass the run directory once (``hydra.run.dir``): the default name holds the time, which differs per process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass
class Dist:
    """This process's place in the job."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def share(self, index):
        """This rank's maps of a batch (``index[rank::world_size]``)."""
        return index[self.rank :: self.world_size] if self.enabled else index

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()

    def close(self) -> None:
        if self.enabled and dist.is_initialized():
            dist.destroy_process_group()


def from_env() -> Dist:
    """The job layout torchrun sets in the environment (single process without it)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return Dist(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))


def setup(device: torch.device) -> tuple[Dist, torch.device]:
    """Initialise the process group when launched by torchrun; returns (Dist, this rank's device)."""
    d = from_env()
    if not d.enabled:
        return d, device
    if device.type == "cuda":
        device = torch.device("cuda", d.local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return d, device


def wrap(model: torch.nn.Module, d: Dist, device: torch.device) -> torch.nn.Module:
    """DistributedDataParallel around ``model`` when distributed, else the model itself."""
    if not d.enabled:
        return model
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return getattr(model, "module", model)
