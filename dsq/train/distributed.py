"""Data-parallel training (``torch.distributed``): one process per core group or GPU, each
taking its slice of every global batch, started by ``torchrun``.

The contract: a run gives the same weights (within float rounding) whatever its world size,
because every rank sees the same global batches and the gradient is the global batch's.

- **Start.** :func:`distributed_runtime` reads the torchrun environment (``RANK``,
  ``WORLD_SIZE``, ``LOCAL_RANK``, ``LOCAL_WORLD_SIZE``, ``MASTER_ADDR``/``MASTER_PORT``) and
  calls ``init_process_group`` (``nccl`` on CUDA, ``gloo`` on the CPU). Without
  ``WORLD_SIZE`` it creates no process group and every :class:`Runtime` method is the
  identity: the single-process code path of before, operation for operation.
- **Batches.** Every rank draws the whole epoch from the same seeded generator (so all agree
  on the global batch order and augmentation) and keeps its contiguous slice of each batch
  (:meth:`Runtime.local`); the train batch size must be divisible by the world size.
- **Gradients.** DDP averages the ranks' gradients. Each rank's loss is a mean over its own
  slice, so :meth:`Runtime.backward` weights it by ``count · world / total`` (1 when the slices
  are equal): the average is then the gradient of the global batch's mean exactly, for any
  loss that is a mean of per-sample terms — the Hungarian-matched cross-entropy (matching is
  per sample) and the SDSFN loss (radial term over each sample's points, axis term per
  sample) both are (``tests/test_train_distributed.py`` checks it numerically).
- **Batch norm** layers normalise with the *global* batch's statistics: ``SyncBatchNorm`` on
  CUDA; on the CPU, where ``SyncBatchNorm`` refuses to run (it needs a GPU), with
  :class:`GlobalBatchNorm`, which all-reduces the per-channel sums with gradients.
- **Dropout** draws the mask of the whole global batch from torch's generator (in the same
  state on every rank) and applies its slice (:class:`GlobalBatchDropout`), so every sample
  gets the mask it gets in one process and the generator stays in step across world sizes.
- **Outputs.** Rank 0 alone validates, prints, writes checkpoints, curves, metrics and the
  model file; it also reads the checkpoint to resume and broadcasts it
  (:meth:`Runtime.broadcast`), so a checkpoint holds only global state (weights, optimiser,
  scheduler, torch generator, epoch) and resumes at any world size.

:func:`relaunch` lets ``dvc repro`` use this: with ``<stage>.launcher.kind: torchrun`` a stage
replaces itself by ``torchrun --standalone --nproc_per_node N -m stages.<stage> ...``.
:func:`measure_steps_per_second` times training steps of a small SDSFN at a world size.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import datetime
import inspect
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.modules.batchnorm import _BatchNorm

from dsq.nets.device import DeviceError, select_device
from dsq.seeding import rng_for
from dsq.train.datasets import TrainingInputError
from dsq.train.settings import LauncherSettings

#: How long a rank waits in a collective for the others (rank 0 validates alone each epoch).
TIMEOUT = datetime.timedelta(minutes=60)

# --------------------------------------------------------------------------- the runtime


@dataclass
class Runtime:
    """Where this process stands in a (possibly one-process) data-parallel run.

    The default is one process without a process group; :func:`distributed_runtime` makes
    the others. ``device`` is this rank's torch device (``cuda:<LOCAL_RANK>`` on GPUs)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    #: This rank's part of the current global batch: (first sample, count, batch size).
    current: tuple[int, int, int] = (0, 0, 0)

    @property
    def is_main(self) -> bool:
        """Rank 0: the one process that reads checkpoints and writes every output."""
        return self.rank == 0

    @property
    def parallel(self) -> bool:
        """More than one process: DDP, global batch norm and slicing are in use."""
        return self.world_size > 1

    # ---- model

    def prepare(self, net: nn.Module) -> nn.Module:
        """The module to train with: ``net`` itself in one process; else ``net`` with its batch
        norms and dropouts made global (replaced in place, parameters kept) wrapped in
        ``DistributedDataParallel``. Keep using ``net`` for state dicts and evaluation: its
        state dict has the single-process keys. Call before creating the optimiser."""
        if not self.parallel:
            return net
        if self.device.type == "cuda":
            converted = nn.SyncBatchNorm.convert_sync_batchnorm(net)
        else:
            converted = GlobalBatchNorm.convert(net)
        if converted is not net:
            raise ValueError("the network itself must not be a batch-norm layer")
        _replace_dropout(net, self)
        device_ids = [self.device.index] if self.device.type == "cuda" else None
        # Buffers (running statistics) are the same on every rank by construction: no need
        # to broadcast them before every forward.
        return nn.parallel.DistributedDataParallel(net, device_ids=device_ids, **_NO_BUFFER_SYNC)

    # ---- batches

    def check_batches(self, stage: str, batch_size: int, sizes: Sequence[int]) -> None:
        """:class:`TrainingInputError` (one line) unless ``batch_size`` is divisible by the world
        size and every batch of the epoch (``sizes``) has a sample for every rank."""
        if batch_size % self.world_size:
            raise TrainingInputError(f"{stage}.batch_size = {batch_size} is not divisible by the world size "
                                     f"{self.world_size} (the number of training processes)")
        small = [s for s in sizes if s < self.world_size]
        if small:
            raise TrainingInputError(f"{stage}: an epoch ends with a batch of {small[0]} samples, fewer than the "
                                     f"{self.world_size} training processes; change samples_per_epoch or batch_size")

    def local(self, batch: Sequence[torch.Tensor]) -> tuple[torch.Tensor, ...]:
        """This rank's contiguous slice (along dim 0) of every tensor of a global batch; ranks
        below ``total % world`` get one sample more. One process: the batch itself."""
        total = len(batch[0])
        if not self.parallel:
            self.current = (0, total, total)
            return tuple(batch)
        base, extra = divmod(total, self.world_size)
        count = base + (self.rank < extra)
        start = self.rank * base + min(self.rank, extra)
        self.current = (start, count, total)
        return tuple(t[start : start + count] for t in batch)

    def backward(self, loss: torch.Tensor) -> None:
        """``loss.backward()`` for this rank's mean loss over its slice, weighted so that DDP's
        average over ranks is the gradient of the global batch's mean."""
        _, count, total = self.current
        if self.parallel and count * self.world_size != total:
            loss = loss * (count * self.world_size / total)
        loss.backward()

    def loss_value(self, loss: torch.Tensor) -> float:
        """The global batch's mean loss from every rank's mean over its slice (a float, the same
        on every rank). One process: ``float(loss)``."""
        if not self.parallel:
            return float(loss.detach())
        _, count, total = self.current
        weighted = (loss.detach().double() * count).reshape(1)
        dist.all_reduce(weighted)
        return float(weighted) / total

    # ---- coordination

    def broadcast(self, make: Callable[[], Any]) -> Any:
        """``make()`` run on rank 0 and its result given to every rank (picklable). An exception
        of ``make`` is raised on every rank, so none waits for a value that will not come."""
        if not self.parallel:
            return make()
        box: list[Any] = [None]
        if self.is_main:
            try:
                box[0] = ("ok", make())
            except Exception as exc:  # noqa: BLE001 - re-raised below, on every rank
                box[0] = ("error", exc)
        dist.broadcast_object_list(box, src=0, device=self.device if self.device.type == "cuda" else None)
        status, value = box[0]
        if status == "error":
            raise value
        return value

    def barrier(self) -> None:
        if self.parallel:
            dist.barrier(device_ids=[self.device.index] if self.device.type == "cuda" else None)


_NO_BUFFER_SYNC = ({"forward_sync_buffers": False}
                   if "forward_sync_buffers" in inspect.signature(nn.parallel.DistributedDataParallel).parameters
                   else {"broadcast_buffers": False})


def _env_int(name: str, default: int | None = None) -> int:
    text = os.environ.get(name)
    if text is None:
        if default is None:
            raise TrainingInputError(f"{name} is not set: start distributed training with torchrun")
        return default
    try:
        return int(text)
    except ValueError:
        raise TrainingInputError(f"environment variable {name} = {text!r} is not an integer") from None


def launched() -> bool:
    """True in a process started by torchrun (or anything that sets ``WORLD_SIZE``)."""
    return "WORLD_SIZE" in os.environ


def env_rank() -> int:
    """This process's rank from the environment (0 without torchrun); reads nothing else."""
    return _env_int("RANK", 0) if launched() else 0


@contextlib.contextmanager
def distributed_runtime(device: str = "auto", timeout: datetime.timedelta = TIMEOUT) -> Iterator[Runtime]:
    """The :class:`Runtime` of this process for the ``device`` preference (``auto``, ``cpu``,
    ``cuda``).

    Without ``WORLD_SIZE`` in the environment: one process, no process group, the device of
    :func:`~dsq.nets.device.select_device`. Under torchrun: ``init_process_group`` with
    ``nccl`` (CUDA; this rank uses ``cuda:LOCAL_RANK``) or ``gloo`` (CPU) from the
    environment. The group is created once per process and kept for later runtimes of the
    process (re-creating a default group over the same rendezvous store races with the other
    ranks' stale keys), destroyed at exit; one the caller initialised is used as it is (its
    backend must suit the device). When the block ends without an exception, the ranks leave
    it together (a barrier): rank 0's outputs are then written."""
    chosen = select_device(device)
    if not launched():
        yield Runtime(device=chosen)
        return
    rank, world = _env_int("RANK"), _env_int("WORLD_SIZE")
    local_rank = _env_int("LOCAL_RANK", rank)
    local_world = _env_int("LOCAL_WORLD_SIZE", world)
    if world < 1 or not 0 <= rank < world:
        raise TrainingInputError(f"RANK = {rank}, WORLD_SIZE = {world}: not a rank of that world")
    if chosen.type == "cuda":
        if local_rank >= torch.cuda.device_count():
            raise DeviceError(f"local rank {local_rank} needs GPU {local_rank}, but {torch.cuda.device_count()} are "
                              "visible: start at most one process per GPU, or use device 'cpu'")
        chosen = torch.device("cuda", local_rank)
        torch.cuda.set_device(chosen)
    if "TORCHELASTIC_RUN_ID" in os.environ:
        _die_with_parent()  # torchrun is the stage: its workers must not outlive it
    if not dist.is_initialized():
        try:
            dist.init_process_group("nccl" if chosen.type == "cuda" else "gloo", init_method="env://",
                                    rank=rank, world_size=world, timeout=timeout,
                                    device_id=chosen if chosen.type == "cuda" else None)
        except ValueError as exc:  # env:// without MASTER_ADDR / MASTER_PORT
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise TrainingInputError(f"cannot start distributed training: {first}") from None
        atexit.register(_destroy_process_group)
    runtime = Runtime(rank, world, local_rank, local_world, chosen)
    yield runtime
    runtime.barrier()


def _destroy_process_group() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when its parent (the torchrun agent) dies, as the stages'
    worker pools do (``kill -9`` of a stage must not leave trainers running)."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, ctypes.c_ulong(signal.SIGKILL), ctypes.c_ulong(0),
                                                ctypes.c_ulong(0), ctypes.c_ulong(0))  # PR_SET_PDEATHSIG
    if os.getppid() != parent or parent == 1:
        os._exit(1)


# --------------------------------------------------------------------------- global layers


class _AllReduceSum(torch.autograd.Function):
    """Sum over ranks, differentiable: the gradient of every rank's input is the sum of the
    ranks' output gradients (each rank's loss depends on every rank's input through it)."""

    @staticmethod
    def forward(ctx: Any, tensor: torch.Tensor) -> torch.Tensor:
        out = tensor.clone(memory_format=torch.contiguous_format)
        dist.all_reduce(out)
        return out

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        out = grad.clone(memory_format=torch.contiguous_format)
        dist.all_reduce(out)
        return out


class GlobalBatchNorm(_BatchNorm):
    """Batch norm over the global batch of all ranks, on any device (``SyncBatchNorm`` runs on
    GPUs only). In training with a process group of more than one rank: the per-channel mean
    and (biased) variance of all ranks' inputs together, by two differentiable all-reduces, and
    the running statistics updated with them (unbiased variance), as one process would with
    the whole batch. Otherwise (evaluation, one process) it is ``BatchNorm``. Same parameters,
    buffers and state-dict keys as ``BatchNorm1d/2d/3d``."""

    def _check_input_dim(self, input: torch.Tensor) -> None:
        if input.dim() < 2:
            raise ValueError(f"expected at least 2D input (got {input.dim()}D input)")

    def forward(self, input: torch.Tensor) -> torch.Tensor:
        self._check_input_dim(input)
        if not (self.training and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(input)
        dims = [0, *range(2, input.dim())]
        shape = [1, -1] + [1] * (input.dim() - 2)
        local = input.numel() // input.shape[1]
        sums = _AllReduceSum.apply(torch.cat([input.sum(dims), input.new_full((1,), float(local))]))
        count = float(sums[-1].detach())
        mean = sums[:-1] / count
        centred = input - mean.view(shape)
        var = _AllReduceSum.apply(centred.pow(2).sum(dims)) / count
        out = centred * torch.rsqrt(var + self.eps).view(shape)
        if self.affine:
            out = out * self.weight.view(shape) + self.bias.view(shape)
        # In the memory layout batch norm's own kernel gives (contiguous, or channels-last for
        # a channels-last image): a dropout after it draws its mask in memory order.
        channels_last = input.dim() == 4 and not input.is_contiguous() and input.is_contiguous(
            memory_format=torch.channels_last)
        out = out.contiguous(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
        if self.track_running_stats and self.running_mean is not None and self.running_var is not None:
            with torch.no_grad():
                self.num_batches_tracked.add_(1)  # type: ignore[union-attr, operator]
                factor = (1.0 / float(self.num_batches_tracked) if self.momentum is None  # type: ignore[arg-type]
                          else self.momentum)
                self.running_mean.mul_(1 - factor).add_(mean.detach(), alpha=factor)
                unbiased = var.detach() * (count / max(count - 1.0, 1.0))
                self.running_var.mul_(1 - factor).add_(unbiased, alpha=factor)
        return out

    @classmethod
    def convert(cls, module: nn.Module) -> nn.Module:
        """``module`` with every ``BatchNorm*d`` below it replaced (in place) by a
        :class:`GlobalBatchNorm` holding the same parameters and buffers, like
        ``SyncBatchNorm.convert_sync_batchnorm``; returns the (new, if it was one) root."""
        out = module
        if isinstance(module, _BatchNorm) and not isinstance(module, (cls, nn.SyncBatchNorm)):
            out = cls(module.num_features, module.eps, module.momentum, module.affine, module.track_running_stats)
            if module.affine:
                with torch.no_grad():
                    out.weight = module.weight
                    out.bias = module.bias
            out.running_mean = module.running_mean
            out.running_var = module.running_var
            out.num_batches_tracked = module.num_batches_tracked
            out.training = module.training
        for name, child in module.named_children():
            out.add_module(name, cls.convert(child))
        return out


class GlobalBatchDropout(nn.Module):
    """Dropout whose mask is the global batch's: the mask of the whole batch is drawn (from
    torch's generator, in the same state on every rank, and in the way ``nn.Dropout`` draws
    it in one process) and this rank's slice of it applied. The generator thus advances
    alike on every rank and at every world size, and every sample gets the mask it gets in
    one process."""

    def __init__(self, p: float, runtime: Runtime) -> None:
        super().__init__()
        self.p = p
        self.runtime = runtime

    def forward(self, input: torch.Tensor) -> torch.Tensor:
        start, count, total = self.runtime.current
        if not self.training or self.p == 0.0 or count == total or len(input) != count:
            return nn.functional.dropout(input, self.p, self.training)
        shape = (total, *input.shape[1:])
        if input.device.type == "cpu":  # at::dropout on the CPU: empty_like(input).bernoulli_(1 - p) / (1 - p)
            noise = _empty_in_layout(input, shape).bernoulli_(1 - self.p).div_(1 - self.p)
        else:  # the fused kernel of GPUs
            noise = torch.native_dropout(_empty_in_layout(input, shape).fill_(1.0), self.p, True)[0]
        return input * noise[start : start + count]

    def extra_repr(self) -> str:
        return f"p={self.p}"


def _empty_in_layout(like: torch.Tensor, shape: Sequence[int]) -> torch.Tensor:
    """An empty tensor of ``shape`` whose memory order of dimensions is that of ``like``."""
    order = sorted(range(like.dim()), key=lambda d: (-like.stride(d), d))
    base = like.new_empty([shape[d] for d in order])
    return base.permute([order.index(d) for d in range(like.dim())])


def _replace_dropout(module: nn.Module, runtime: Runtime) -> None:
    for name, child in module.named_children():
        if type(child) is nn.Dropout:
            setattr(module, name, GlobalBatchDropout(child.p, runtime))
        elif isinstance(child, nn.modules.dropout._DropoutNd) and child.p > 0:
            raise ValueError(f"{type(child).__name__} has no global-batch version for data-parallel training")
        else:
            _replace_dropout(child, runtime)


# --------------------------------------------------------------------------- launching


def torchrun_command(module: str, argv: Sequence[str], nproc_per_node: int) -> list[str]:
    """The command that runs ``python -m <module> <argv>`` in ``nproc_per_node`` processes on
    this machine (torchrun's standalone rendezvous picks a free port)."""
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1",
            "--nproc_per_node", str(nproc_per_node), "-m", module, *argv]


def relaunch(launcher: LauncherSettings, stage: str, module: str, argv: Sequence[str]) -> None:
    """Replace this process by torchrun running ``python -m <module> <argv>`` when the stage's
    ``launcher`` (``<stage>.launcher``, from the stage's settings:
    :mod:`dsq.train.settings`) is of kind ``torchrun`` and this process was not started by
    torchrun; otherwise return. (How ``dvc repro`` trains in several processes.)"""
    if launcher.kind == "single" or launched():
        return
    command = torchrun_command(module, argv, launcher.nproc_per_node)
    print(f"{stage}: running {' '.join(command[2:])}", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os.execv(sys.executable, command)


def enter_stage(launcher: LauncherSettings, stage: str, command: Sequence[str] | None,
                folders: Sequence[Path]) -> None:
    """How a training stage's driver starts: re-executed under torchrun when ``launcher`` asks
    for it and ``command`` (``[module, *argv]``, the command line that started it; None: no
    relaunch, as in tests) is given (:func:`relaunch`); then, on rank 0 alone (the one that
    writes), each of ``folders`` opened as a results folder (a user's folder is refused)."""
    from dsq.atomic import open_results_dir

    if command is not None:
        relaunch(launcher, stage, command[0], list(command[1:]))
    if env_rank() == 0:
        for folder in folders:
            open_results_dir(folder)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (for ``MASTER_PORT``)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def set_env(rank: int, world_size: int, port: int, local_world_size: int | None = None) -> None:
    """The torchrun environment for one process on this machine (for tests and benchmarks that
    start ranks with ``torch.multiprocessing``)."""
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world_size), LOCAL_RANK=str(rank),
                      LOCAL_WORLD_SIZE=str(local_world_size or world_size), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))


# --------------------------------------------------------------------------- measuring


def _timing_worker(rank: int, world_size: int, port: int, steps: int, warmup: int, settings: dict[str, Any],
                   results: Any) -> None:
    import numpy as np

    from dsq.nets.fit_loss import fit_loss
    from dsq.nets.sdsfn import build_sdsfn
    from dsq.train.runtime import configure_threads

    if world_size > 1:
        set_env(rank, world_size, port)
    else:  # the one-process code path, whatever the parent's environment
        for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE"):
            os.environ.pop(name, None)
    with distributed_runtime("cpu") as rt:
        if settings["threads"]:
            torch.set_num_threads(settings["threads"])
        else:
            configure_threads(rt.local_world_size)
        torch.manual_seed(0)
        net = build_sdsfn(settings, True)
        model = rt.prepare(net)
        optimiser = torch.optim.AdamW(net.parameters(), lr=1e-3)
        rng = rng_for(0, "step-benchmark")
        b, n = settings["batch_size"], settings["points"]
        points = torch.from_numpy(rng.normal(0, 0.03, (b, n, 3)).astype(np.float32))
        surface = torch.from_numpy(rng.normal(0, 0.03, (b, 2 * n, 3)).astype(np.float32))
        z = torch.zeros(b, 3)
        z[:, 2] = 1.0
        seconds, cpu = [], []
        for i in range(warmup + steps):
            began, began_cpu = time.perf_counter(), time.process_time()
            pts, surf, zt = rt.local((points, surface, z))
            params, pose = model(pts)
            loss, _ = fit_loss(params, pose, surf, zt, 0.1)
            optimiser.zero_grad(set_to_none=True)
            rt.backward(loss)
            optimiser.step()
            rt.loss_value(loss)
            if i >= warmup:
                seconds.append(time.perf_counter() - began)
                cpu.append(time.process_time() - began_cpu)
        if rt.is_main:
            results.put((seconds, cpu))


def measure_steps_per_second(world_size: int, steps: int = 20, batch_size: int = 16, points: int = 256,
                             widths: Sequence[int] = (32, 32, 64), k: int = 16, embedding: int = 128,
                             head: Sequence[int] = (128, 64), warmup: int = 3, threads: int | None = None,
                             ) -> dict[str, float]:
    """Time ``steps`` training steps (forward, backward, AdamW) of an SDSFN of the given size on
    a fixed global batch of ``batch_size`` clouds of ``points`` points, in ``world_size`` gloo
    processes on this machine (1: one process without a process group, the stages' code path),
    after ``warmup`` steps. Each process uses ``threads`` intra-op threads (default: its share
    of the cores, as the stages do). Returns the median and mean wall seconds per step, steps/s
    and samples/s (rank 0's clock, the step including its all-reduces), and rank 0's median
    CPU seconds per step (all its threads; less sensitive to other load on the machine)."""
    import statistics

    import torch.multiprocessing as mp

    if batch_size % world_size:
        raise ValueError(f"batch_size {batch_size} is not divisible by world_size {world_size}")
    settings = {"widths": list(widths), "k": k, "embedding": embedding, "head": list(head),
                "batch_size": batch_size, "points": points, "threads": threads}
    context = mp.get_context("spawn")
    results = context.SimpleQueue()
    mp.start_processes(_timing_worker, args=(world_size, free_port(), steps, warmup, settings, results),
                       nprocs=world_size, join=True, start_method="spawn")
    seconds, cpu = results.get()
    median = statistics.median(seconds)
    return {"world_size": world_size, "threads": threads or 0, "steps": steps, "batch_size": batch_size, "points": points,
            "seconds_per_step": median, "mean_seconds_per_step": statistics.fmean(seconds),
            "cpu_seconds_per_step": statistics.median(cpu),
            "steps_per_second": 1.0 / median, "samples_per_second": batch_size / median}


__all__ = [
    "GlobalBatchDropout",
    "GlobalBatchNorm",
    "Runtime",
    "distributed_runtime",
    "env_rank",
    "free_port",
    "launched",
    "measure_steps_per_second",
    "relaunch",
    "set_env",
    "torchrun_command",
]
