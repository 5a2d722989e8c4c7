"""Where a campaign's jobs run, and its append-only results files.

Both campaign drivers (:mod:`experiments.sweep` for Figure 4.5 and :mod:`experiments.transfer_table`
for Table 4.1) submit plain functions through a runner: a local spawn process pool, inline
(``workers=0``), or a Ray cluster (ray is imported only then). Only the driver process writes
results: one JSON line per finished job (:func:`experiments.results.append_jsonl`), read back by
:func:`read_results`, which ignores a line torn by an interrupted append.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.pipeline import PipelineError


class ClusterError(PipelineError):
    """A Ray cluster that cannot be used (ray missing, address unreachable)."""


@dataclass(frozen=True)
class CampaignConfig:
    """Where a campaign's jobs run: the fields every campaign config shares (base class of
    :class:`~experiments.sweep.SweepConfig` and :class:`~experiments.transfer_table.TableConfig`)."""

    workers: int = 2
    """Local worker processes (0: run inline in this process); ignored with ``ray_address``."""
    ray_address: str | None = None
    """Ray cluster address (``auto``, ``ray://host:10001``, ...); None: local pool."""
    threads: int = 1
    """Torch threads per job."""
    precision: str = "auto"
    """DQN and classifier forward passes: 'auto', 'fp32' or 'bf16' (abstraction.compute)."""

    def check_campaign(self, error: type[Exception]) -> None:
        """Raise ``error`` naming a bad worker or thread count."""
        if self.workers < 0:
            raise error(f"workers must be >= 0, got {self.workers!r}")
        if self.threads < 1:
            raise error(f"threads must be >= 1, got {self.threads!r}")


def fingerprint(obj: Any) -> str:
    """Short hash of a JSON-able ``obj``: what a cached or appended result was made with."""
    return hashlib.sha1(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:12]


def jsonable(config: Any) -> Any:
    """A dataclass as plain JSON values (for fingerprints and logs)."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))


def read_results(path: Path) -> list[dict[str, Any]]:
    """Finished cells of ``path`` (a torn last line from an interrupted append is ignored)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


class _LocalRunner:
    """Jobs on a spawn process pool, or inline with ``workers=0``."""

    def __init__(self, workers: int) -> None:
        self.pool = None
        if workers > 0:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if self.pool is not None:
            return self.pool.submit(fn, *args)
        from concurrent.futures import Future

        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 -- re-raised by result()
            fut.set_exception(exc)
        return fut

    def wait_any(self, pending: set[Any]) -> set[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return set(done)

    @staticmethod
    def result(fut: Any) -> Any:
        return fut.result()

    def put(self, obj: Any) -> Any:
        return obj

    def close(self, cancel: bool = False) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Raise :class:`ClusterError` unless a TCP connection to a ``host:port`` (or
    ``ray://host:port``) cluster address opens within ``timeout_s``.

    ``ray.init`` retries an unreachable address for minutes; this fails in seconds with the
    address named. ``auto`` and other non-``host:port`` forms are left to ray.
    """
    import socket

    target = address.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ClusterError(f"cannot reach the Ray cluster at {address!r} ({exc.strerror or exc}); start one "
                         f"with `ray get-auth-token --generate` and `ray start --head`, or check the "
                         f"address") from None


class _RayRunner:
    """Jobs as Ray tasks on the cluster at ``address``."""

    def __init__(self, address: str, threads: int) -> None:
        try:
            import ray
        except ImportError:
            raise ClusterError(f"--ray-address {address!r} needs ray, which is not installed; "
                             f"install the extra: pip install -e '.[sweeps]'") from None
        self.ray = ray
        if not ray.is_initialized():
            check_reachable(address)
            try:
                ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
            except (ConnectionError, ray.exceptions.RaySystemError, RuntimeError) as exc:
                raise ClusterError(f"cannot connect to the Ray cluster at {address!r}: "
                                 f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        self.remote = {}
        self.threads = threads

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if fn not in self.remote:
            self.remote[fn] = self.ray.remote(num_cpus=self.threads)(fn)
        return self.remote[fn].remote(*args)

    def wait_any(self, pending: set[Any]) -> set[Any]:
        done, _ = self.ray.wait(list(pending), num_returns=1)
        return set(done)

    def result(self, ref: Any) -> Any:
        return self.ray.get(ref)

    def put(self, obj: Any) -> Any:
        return self.ray.put(obj)

    def close(self, cancel: bool = False) -> None:
        pass


def make_runner(config: CampaignConfig) -> Any:
    """The runner of a campaign ``config`` (fields ``ray_address``, ``threads``, ``workers``): Ray
    tasks on that cluster, else a local process pool (inline with ``workers=0``). Runners have
    ``submit(fn, *args)``, ``wait_any(pending)``, ``result(future)``, ``put(obj)`` and ``close()``."""
    if config.ray_address:
        return _RayRunner(config.ray_address, config.threads)
    return _LocalRunner(config.workers)


