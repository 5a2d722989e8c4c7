"""Where a campaign's jobs run: the fields every campaign config shares, and the engine's errors."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import dataclass, field

from experiments.pipeline import PipelineError
from sim.config_fields import OMIT_AT_DEFAULT

_checks_deferred: ContextVar[bool] = ContextVar("campaign_checks_deferred", default=False)


@contextlib.contextmanager
def deferred_checks() -> Iterator[None]:
    """Build campaign configs without checking them (a command line checks the finished config
    itself, so that a bad value is reported as the project's one-line error)."""
    token = _checks_deferred.set(True)
    try:
        yield
    finally:
        _checks_deferred.reset(token)


class CampaignError(PipelineError):
    """A bad campaign setting or a ledger that cannot be resumed (the message names the value)."""


class ClusterError(CampaignError):
    """A Ray cluster that cannot be used (ray missing, address unreachable)."""


@dataclass(frozen=True)
class CampaignConfig:
    """Base of every campaign config: where its jobs run and how its ledger is read."""

    workers: int = 2
    """Local worker processes (0: run inline in this process); ignored with ray_address."""
    ray_address: str | None = None
    """Ray cluster address (auto, ray://host:10001, host:6379); None: the local pool."""
    threads: int = 1
    """Torch threads per job."""
    precision: str = "auto"
    """DQN and classifier forward passes: auto (bf16 where the hardware has bf16 matrix units), fp32 or bf16."""
    keep_other_protocols: bool = False
    """Reuse ledger records made under another protocol version instead of refusing the file."""
    report_only: bool = False
    """Run no job: report the records the ledger holds (a running campaign's results so far)."""
    reuse_from: tuple[str, ...] = ()
    """Other campaign folders of this experiment: a job whose record one of them holds with the
    same settings (key and fingerprint) counts as finished here and is not run again, and a
    cached value (a dataset, a source DQN, a partition) missing here is read from theirs."""
    only: tuple[str, ...] = ()
    """Record keys to run now, as shell-style patterns (``trial/stack2-stairs3/t1/*``), with the
    cached values they need; the campaign's other jobs wait for a run without it. Empty: all."""
    leave_held_jobs: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    """End once nothing is left that this driver can start, leaving the jobs another driver of the
    folder holds (and those waiting for them) to it, instead of waiting for them: for a chain of
    commands run by two drivers, so that the first to run out goes on to the next command."""
    plan: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    """Run no job: print what is left (the missing records in the order a run makes them, the
    cached values they wait for, and an estimate from the finished records' cost) and exit."""

    def __post_init__(self) -> None:
        if not _checks_deferred.get():
            self.check()

    def check(self) -> None:
        """Raise :class:`CampaignError` naming the first bad setting (subclasses extend it)."""
        from abstraction.compute import PRECISIONS

        if self.workers < 0:
            raise CampaignError(f"workers must be >= 0, got {self.workers!r}")
        if self.threads < 1:
            raise CampaignError(f"threads must be >= 1, got {self.threads!r}")
        if self.precision not in PRECISIONS:
            raise CampaignError(f"precision must be one of {list(PRECISIONS)}, got {self.precision!r}")
