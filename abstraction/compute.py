"""Where and how the project's networks compute: device, numeric precision, torch threads.

Shared by the classifiers and the learners above them, and by the experiment runners that set up
worker processes, so no library module needs the command lines for it.

Precision ``"bf16"`` runs forward passes under ``torch.autocast`` with bfloat16 (matrix units:
AMX / AVX512-BF16 through oneDNN on a CPU, tensor cores on a GPU); weights, optimiser state and
losses stay float32. ``"auto"`` picks bf16 where the hardware has bf16 matrix units and fp32
elsewhere. Conv networks and their inputs use the channels-last memory format, which oneDNN
prefers in either precision.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from functools import lru_cache

import torch

from abstraction.errors import AbstractionError

PRECISIONS = ("auto", "fp32", "bf16")
"""Names a ``precision`` setting accepts."""


class ComputeError(AbstractionError):
    """A bad thread count, device name, precision or optimiser setting (the classifier and DQN
    configs catch it and raise their own error with its message)."""


def set_threads(n: int) -> None:
    """Torch intra-op threads (1 avoids oversubscription on small shared machines)."""
    if not isinstance(n, int) or n < 1:
        raise ComputeError(f"threads must be an integer >= 1, got {n!r}")
    torch.set_num_threads(n)


def resolve_device(name: str | None) -> torch.device:
    """``name`` as a device: None or ``"auto"`` gives CUDA when available, else the CPU."""
    if name is None or name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise ComputeError(f"unknown torch device {name!r}: {exc}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ComputeError(f"device {name!r} requested but CUDA is not available")
    return device


@lru_cache(maxsize=None)
def cpu_has_bf16_units() -> bool:
    """Whether this CPU has bf16 matrix units oneDNN uses (AMX tiles or AVX512-BF16)."""
    probes = (getattr(torch.cpu, "_is_amx_tile_supported", None),
              getattr(torch.cpu, "_is_avx512_bf16_supported", None))
    return any(bool(p()) for p in probes if p is not None)


def check_precision(name: str) -> None:
    if name not in PRECISIONS:
        raise ComputeError(f"precision must be one of {PRECISIONS}, got {name!r}")


def resolve_precision(name: str, device: torch.device) -> str:
    """``"fp32"`` or ``"bf16"`` for a ``precision`` setting on ``device``."""
    check_precision(name)
    if name != "auto":
        return name
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    if device.type == "cpu":
        return "bf16" if cpu_has_bf16_units() else "fp32"
    return "fp32"


def autocast(precision: str, device: torch.device) -> contextlib.AbstractContextManager[None]:
    """The forward-pass context of a resolved ``precision``: bf16 autocast, or nothing for fp32."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def channels_last(x: torch.Tensor) -> torch.Tensor:
    """A 4-d tensor in the channels-last memory format (others unchanged)."""
    return x.contiguous(memory_format=torch.channels_last) if x.dim() == 4 else x


@contextlib.contextmanager
def threads(n: int) -> Iterator[None]:
    """Run a block with ``n`` torch threads, restoring the previous count after."""
    before = torch.get_num_threads()
    set_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor string elsewhere)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine() or "unknown"


def machine_description() -> dict[str, object]:
    """What computes here, as a record field: the CPU model and its logical CPUs, whether it has
    bf16 matrix units (so what ``precision="auto"`` gives on the CPU), the GPU if any and torch's
    version. Core-seconds and ``auto`` results of different machines are not comparable; records
    that carry this say which machine made them."""
    import os

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"cpu": cpu_model(), "cpus": os.cpu_count(), "cpu_bf16_units": cpu_has_bf16_units(),
            "cpu_auto_precision": resolve_precision("auto", torch.device("cpu")), "gpu": gpu,
            "torch": torch.__version__}
