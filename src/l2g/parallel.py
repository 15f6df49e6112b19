"""Data-parallel training on one machine: ``train.processes`` single-threaded replicas.

A training step of one view keeps two cores only partly busy through torch's intra-op
threads (the point clouds are small; ``benchmarks/training.py`` measures it).  With
``train.processes: 2`` each of two processes draws its own half of every epoch's
views, computes its gradient with ``train.threads // processes`` threads, and the two
gradients are averaged (one gloo all-reduce per step, in the same fixed order on every
rank) before the same optimizer step on each, so every replica holds the same weights
bit for bit.  A step then sees ``processes`` views: an epoch is ``views_per_epoch /
processes`` steps, the schedule counts those steps.  Rank 0 is the calling process: it
validates, logs (the epoch's terms gathered from every rank), writes the resume state and
the checkpoint; the other ranks are spawned processes that build the same data and model
from the same parameters.  One process (the default) runs no distributed code at all.
"""
from __future__ import annotations

import datetime
import multiprocessing
import os
import tempfile
from pathlib import Path

import torch
import torch.distributed as dist


class Replicas:
    """This process' place among the data-parallel replicas (rank 0 of `world` leads)."""

    def __init__(self, rank: int, world: int):
        self.rank, self.world = rank, world

    @property
    def lead(self) -> bool:
        return self.rank == 0

    def same_start(self, model: torch.nn.Module) -> None:
        """Every replica starts from rank 0's weights."""
        for tensor in model.state_dict().values():
            dist.broadcast(tensor, 0)

    def average(self, model: torch.nn.Module, loss: torch.Tensor) -> float:
        """Average every parameter's gradient over the replicas (a missing gradient counts
        as zero) and return the mean loss, in one all-reduce of one flat buffer."""
        params = [p for p in model.parameters() if p.requires_grad]
        flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params]
                         + [loss.detach().reshape(1).to(params[0].dtype)])
        dist.all_reduce(flat)
        flat /= self.world
        offset = 0
        for p in params:
            n = p.numel()
            if p.grad is None:
                p.grad = torch.empty_like(p)
            p.grad.copy_(flat[offset:offset + n].view_as(p))
            offset += n
        return float(flat[-1])

    def gather(self, rows: list) -> list:
        """Every replica's rows, rank by rank (on every rank)."""
        everyone = [None] * self.world
        dist.all_gather_object(everyone, rows)
        return [row for part in everyone for row in part]


def _replica(rank: int, world: int, init_file: str, threads: int, call, args: tuple) -> None:
    """A spawned replica: join the group, run `call(*args, progress=False, replicas=...)`."""
    try:        # an exception's traceback is printed by multiprocessing, and the exit code is 1
        torch.set_num_threads(threads)
        dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world,
                                timeout=datetime.timedelta(minutes=30))
        call(*args, progress=False, replicas=Replicas(rank, world))
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()


def run_replicated(world: int, threads: int, call, args: tuple, lead_kwargs: dict | None = None):
    """Run ``call(*args, replicas=...)`` on `world` data-parallel replicas; this process is
    rank 0, gets `lead_kwargs` too (e.g. a progress callback, which need not pickle), and
    its result is returned.  `call` must be a module-level function (the other ranks are
    spawned, fresh interpreters, called with ``progress=False``) that builds its data and
    model from `args`."""
    if world < 2:
        raise ValueError(f"data-parallel training needs at least 2 processes, got {world}")
    handle, init_file = tempfile.mkstemp(prefix="l2g_replicas_")
    os.close(handle)
    os.unlink(init_file)            # the file store must not exist before the group forms
    context = multiprocessing.get_context("spawn")
    children = [context.Process(target=_replica, args=(rank, world, init_file, threads, call, args), daemon=True)
                for rank in range(1, world)]
    for child in children:
        child.start()
    try:
        torch.set_num_threads(threads)
        dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=0, world_size=world,
                                timeout=datetime.timedelta(minutes=30))
        result = call(*args, replicas=Replicas(0, world), **(lead_kwargs or {}))
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
        for child in children:
            child.join(timeout=60)
            if child.is_alive():
                child.terminate()
        Path(init_file).unlink(missing_ok=True)
    failed = [c.exitcode for c in children if c.exitcode]
    if failed:
        raise RuntimeError(f"a training replica failed (exit code {failed[0]}); its traceback is above")
    return result
