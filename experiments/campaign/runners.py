"""Where a campaign's jobs run: a local spawn process pool, inline (``workers=0``), or a Ray cluster.

A runner has ``submit(fn, *args) -> future``, ``wait_any(futures, timeout) -> finished futures``
(none if ``timeout`` [s] passes first), ``result(future)``, ``put(value) -> what to pass a
worker``, and ``close(cancel)``; with ``cancel`` it stops every job it runs (the pool's worker
processes are terminated), so a stopped driver leaves no worker behind.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from experiments.campaign.config import CampaignConfig, ClusterError


class LocalRunner:
    """Jobs on a spawn process pool of ``workers`` processes, or inline with ``workers=0``."""

    def __init__(self, workers: int) -> None:
        self.pool = None
        self.capacity: int | None = max(1, workers)
        """Jobs handed to the pool at once (the engine keeps the rest, in priority order)."""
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
        except Exception as exc:  # noqa: BLE001 -- re-raised by result(); interrupts propagate
            fut.set_exception(exc)
        return fut

    def wait_any(self, pending: set[Any], timeout: float | None = None) -> set[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
        return set(done)

    @staticmethod
    def result(fut: Any) -> Any:
        return fut.result()

    def put(self, obj: Any) -> Any:
        return obj

    def close(self, cancel: bool = False) -> None:
        if self.pool is None:
            return
        if cancel:
            # shutdown(cancel_futures=True) drops queued jobs but lets running ones finish, which
            # can take an hour; a stopped campaign must not leave them running.
            processes = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for p in processes:
                if p.is_alive():
                    p.terminate()
            for p in processes:
                p.join(timeout=5)
                if p.is_alive():
                    p.kill()
        else:
            self.pool.shutdown(wait=True)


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


class RayRunner:
    """Jobs as Ray tasks on the cluster at ``address``, ``threads`` CPUs each."""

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
        self.remote: dict[Callable[..., Any], Any] = {}
        self.threads = threads
        self.capacity: int | None = None  # Ray schedules by its resources: hand it every ready job
        self.submitted: list[Any] = []

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if fn not in self.remote:
            self.remote[fn] = self.ray.remote(num_cpus=self.threads)(fn)
        ref = self.remote[fn].remote(*args)
        self.submitted.append(ref)
        return ref

    def wait_any(self, pending: set[Any], timeout: float | None = None) -> set[Any]:
        done, _ = self.ray.wait(list(pending), num_returns=1, timeout=timeout)
        return set(done)

    def result(self, ref: Any) -> Any:
        return self.ray.get(ref)

    def put(self, obj: Any) -> Any:
        return self.ray.put(obj)

    def close(self, cancel: bool = False) -> None:
        if cancel:
            for ref in self.submitted:
                try:
                    self.ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 -- a finished task cannot be cancelled; nothing to do
                    pass


def make_runner(config: CampaignConfig) -> LocalRunner | RayRunner:
    """The runner of a campaign ``config``: Ray tasks on ``ray_address``, else a local process
    pool of ``workers`` (inline with 0)."""
    if config.ray_address:
        return RayRunner(config.ray_address, config.threads)
    return LocalRunner(config.workers)
