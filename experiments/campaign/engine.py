"""The stage graph of a campaign and the loop that runs it.

Jobs come in two kinds: a job with ``outputs`` caches its value in files (a dataset, a fitted
classifier) that later jobs name in ``needs``; a job without outputs produces one record of the
ledger (a cell, a trial). :func:`run_jobs` works out which record jobs are missing from the
ledger and which cached values they still need, then runs every job whose inputs exist, in the
order the jobs are listed, as soon as they exist, so work that needs nothing (a DQN from
scratch) starts at once while another job collects a dataset. Only the driver writes the
ledger and the cached values, and several drivers may share one campaign folder: each claims a
job before it runs it (:mod:`experiments.campaign.claims`) and leaves the jobs another holds to
it, waiting for their values or taking them over when their holder ends without them.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.campaign.artifacts import Artifact
from experiments.campaign.claims import JobClaims
from experiments.campaign.config import CampaignError
from experiments.campaign.ledger import Ledger

CHECKPOINT_DIR = "checkpoints"
"""Inside a campaign's ``OUT``: the running jobs' checkpoints, so that a job stopped with its
session resumes where it was; a job removes its file when it finishes. OPI's (``*.opi``, written
after every fit of g) are committed with the records, so a partition resumes from its last fit on a
fresh clone too; the rest (a trial's DQN and replay, g's per-minute fit progress, the fit cache)
stays local (``.gitignore``)."""


CLAIM_POLL_S = 30.0
"""How often [s] a driver looks again at the jobs another driver of its folder holds."""


FIT_CACHE_DIR = "fits"
"""Inside a campaign's checkpoint folder: g's finished fits, keyed by everything each depends on
and shared by the campaign's OPI runs (cells of one dataset, a source's partitions), so a fit two
runs both reach is trained once (:mod:`abstraction.classifiers.fit_checkpoint`). Not committed;
deleting it costs only time."""


def fit_cache_beside(checkpoint: str | os.PathLike[str] | None) -> Path | None:
    """The fit cache of the campaign whose job checkpoints to ``checkpoint`` (None: none)."""
    return None if checkpoint is None else Path(checkpoint).parent / FIT_CACHE_DIR


def checkpoint_path(out: str | os.PathLike[str], key: str, fingerprint: str, suffix: str) -> Path:
    """Where the campaign in ``out`` keeps the checkpoint of job ``key`` (its ``/`` as ``_``) made
    with settings ``fingerprint``; ``suffix`` names the format (``.pt``, ``.opi``)."""
    return Path(out) / CHECKPOINT_DIR / f"{key.replace('/', '_')}_{fingerprint}{suffix}"


@dataclass(frozen=True)
class Job:
    """One unit of a campaign.

    ``fn(*args, *inputs)`` runs in a worker, ``inputs`` being the values ``needs`` names, in
    order; each is an :class:`Artifact` (local workers read it: use
    :func:`~experiments.campaign.resolve`) or the value itself (Ray).
    """

    key: str
    """Unique name in the campaign, e.g. ``dataset/Stack-v0/s0``; a record's key in the ledger."""
    fn: Callable[..., Any]
    """A module-level function (it is pickled to the workers)."""
    args: tuple[Any, ...] = ()
    """Its leading arguments (picklable)."""
    needs: tuple[str, ...] = ()
    """Inputs: ``job-key:output`` of other jobs' outputs (``job-key`` alone where it has one)."""
    outputs: Mapping[str, Artifact] = field(default_factory=dict)
    """Cached values by name; ``fn`` returns a dict with these names. Empty: ``fn`` returns the
    job's record (a JSON-able dict) for the ledger."""
    fingerprint: str = ""
    """What a record job's value depends on (checked against the ledger's record)."""

    @property
    def is_record(self) -> bool:
        return not self.outputs

    def complete(self) -> bool:
        """A cached job whose every output exists (never true of a record job)."""
        return bool(self.outputs) and all(a.exists() for a in self.outputs.values())


@dataclass
class CampaignRun:
    """What a call of :func:`run_jobs` did."""

    records: dict[str, dict[str, Any]]
    """Every finished record of the campaign's record jobs (old and new), by key."""
    new_keys: list[str]
    """Keys of the records made by this call, in the order they finished."""
    ran: list[str]
    """Keys of the jobs with outputs this call ran (the others were on disk or not needed)."""
    wall_s: float


@contextlib.contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into KeyboardInterrupt in the main thread for the duration, so that a stopped
    driver takes the same path as Ctrl-C: workers stopped, ledger intact."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"stopped by signal {signum}")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_record_job(fn: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    """Run a record job's ``fn`` where the runner puts it (a pool process, a Ray node) and add
    ``machine`` (:func:`abstraction.compute.machine_description`) to its value: core-seconds and
    ``precision="auto"`` results depend on the machine that made them."""
    from abstraction.compute import machine_description

    value = fn(*args)
    if not isinstance(value, dict):
        raise CampaignError(f"a record job returns a dict, {getattr(fn, '__name__', fn)!r} returned "
                            f"{type(value).__name__}")
    return value if "machine" in value else {**value, "machine": machine_description()}


EARLIER_COST = "earlier_cost"
"""The key under which a cached job's value may say what its earlier sessions spent on it,
``{"wall_s": ..., "core_s": ...}``, when it resumed from its checkpoint (a partition's OPI knows
it): the cost log then counts the whole job, where this process saw only its last part."""


def with_earlier_cost(value: dict[str, Any], earlier: Mapping[str, float] | None) -> dict[str, Any]:
    """``value`` with what a resumed job's earlier sessions spent under :data:`EARLIER_COST`
    (``earlier``: ``{"wall_s", "core_s"}``; None, or both zero, for a job that did not resume or
    whose earlier part is not known: the value is left as it is)."""
    if earlier is not None and (earlier["wall_s"] or earlier["core_s"]):
        value[EARLIER_COST] = {"wall_s": float(earlier["wall_s"]), "core_s": float(earlier["core_s"])}
    return value


def whole_cost(t0: float, cpu0: float, resumed: bool, earlier: Mapping[str, float] | None) -> dict[str, Any]:
    """A job's cost fields for its record or summary: ``wall_s`` and ``core_s`` since ``t0``
    (``time.perf_counter``) and ``cpu0`` (``time.process_time``), plus, for a job ``resumed`` from
    its checkpoint, the earlier sessions' part ``earlier`` (``{"wall_s", "core_s"}``) with
    ``resumed: True``; where that part is not known (``earlier`` None), ``wall_s`` is this
    process's and ``core_s`` is left out rather than understated."""
    if not resumed:
        earlier = {"wall_s": 0.0, "core_s": 0.0}
    cost: dict[str, Any] = {"wall_s": time.perf_counter() - t0 + (float(earlier["wall_s"]) if earlier else 0.0)}
    if earlier is not None:
        cost["core_s"] = time.process_time() - cpu0 + float(earlier["core_s"])
    if resumed:
        cost["resumed"] = True
    return cost


def run_cached_job(fn: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    """Run a cached job's ``fn`` where the runner puts it and return ``{"value": its value,
    "cost": {"wall_s", "core_s", "machine"}}``: the time it took there, for the ledger's cost log,
    plus the earlier sessions' part where the value carries it under :data:`EARLIER_COST` (taken
    out of the value; the cost then has ``resumed: True``)."""
    from abstraction.compute import machine_description

    t0, cpu0 = time.perf_counter(), time.process_time()
    value = fn(*args)
    cost: dict[str, Any] = {"wall_s": time.perf_counter() - t0, "core_s": time.process_time() - cpu0,
                            "machine": machine_description()}
    earlier = value.pop(EARLIER_COST, None) if isinstance(value, dict) else None
    if earlier is not None:
        cost["wall_s"] += float(earlier["wall_s"])
        cost["core_s"] += float(earlier["core_s"])
        cost["resumed"] = True
    return {"value": value, "cost": cost}


def _split_need(need: str) -> tuple[str, str | None]:
    key, sep, output = need.partition(":")
    return key, (output if sep else None)


def index_jobs(jobs: list[Job]) -> dict[str, Job]:
    """The jobs by key; two jobs with one key are refused."""
    by_key: dict[str, Job] = {}
    for job in jobs:
        if job.key in by_key:
            raise CampaignError(f"two jobs share the key {job.key!r}")
        by_key[job.key] = job
    return by_key


def _output_of(by_key: Mapping[str, Job], need: str) -> tuple[Job, str]:
    key, output = _split_need(need)
    if key not in by_key:
        raise CampaignError(f"a job needs {need!r}, which no job of the campaign makes")
    job = by_key[key]
    if output is None:
        if len(job.outputs) != 1:
            raise CampaignError(f"{need!r} must name one of {sorted(job.outputs)}")
        output = next(iter(job.outputs))
    if output not in job.outputs:
        raise CampaignError(f"{need!r}: job {key!r} has no output {output!r} (has {sorted(job.outputs)})")
    return job, output


def check_only(jobs: list[Job], only: tuple[str, ...]) -> None:
    """Refuse, by name, an ``only`` pattern that matches no record job."""
    for pattern in only:
        if not any(j.is_record and fnmatch.fnmatchcase(j.key, pattern) for j in jobs):
            examples = [j.key for j in jobs if j.is_record][:3]
            raise CampaignError(f"only: {pattern!r} matches no record job of the campaign (keys look like {examples})")


def work_needed(jobs: list[Job], records: Mapping[str, Any], only: tuple[str, ...] = ()) -> set[str]:
    """Keys of the jobs a run must do: the record jobs missing from ``records`` that match
    ``only`` (all when empty), and every cached job whose output one of them needs, directly or
    not, and that is not on disk."""
    by_key = index_jobs(jobs)
    needed: set[str] = set()

    def require(job: Job) -> None:
        if job.key in needed:
            return
        needed.add(job.key)
        for need in job.needs:
            dep, output = _output_of(by_key, need)
            if not dep.outputs[output].exists():
                require(dep)

    for job in jobs:
        if job.is_record and job.key not in records and (
                not only or any(fnmatch.fnmatchcase(job.key, p) for p in only)):
            require(job)
    return needed


def run_jobs(jobs: list[Job], *, runner: Any, ledger: Ledger, ship_values: bool = False,
             on_record: Callable[[dict[str, Any]], None] | None = None, run_nothing: bool = False,
             only: tuple[str, ...] = (), claim_poll_s: float = CLAIM_POLL_S,
             grow: Callable[[], list[Job]] | None = None, wait_for_held: bool = True) -> CampaignRun:
    """Run the missing record jobs of ``jobs`` and whatever cached values they still need, at
    most ``runner.capacity`` at a time (where the runner has one), each time the first ready
    ones in list order.

    Args:
        jobs: the whole campaign, in priority order (earlier jobs are submitted first).
        runner: where jobs run (:func:`~experiments.campaign.make_runner`); closed on return.
        ledger: the experiment's ledger; every new record is appended as its job finishes.
        ship_values: pass inputs as values through ``runner.put`` (Ray: workers may not share
            this disk) instead of as artifacts a local worker reads.
        on_record: called with each new record.
        run_nothing: only read the ledger (a running campaign's report so far).
        only: run just the missing record jobs whose keys match one of these shell-style patterns
            (and what they need); every record the ledger holds is still returned. A pattern
            that matches no record job is refused by name.
        claim_poll_s: while another driver of the same folder holds a job this run needs (see
            the module doc), how often [s] to look whether it finished or was let go.
        grow: for a campaign whose later jobs follow from earlier records: called after each
            new record (this run's or another driver's) for the whole job list again; where it
            holds record jobs ``jobs`` lacks, it replaces ``jobs``, and the jobs it adds take
            their place in its priority order from then on.
        wait_for_held: wait for the jobs another driver holds (the default); False: end once
            nothing is left that this driver can start, leaving those jobs, and the jobs that
            wait for them, to the other driver.

    A job is claimed just before it is submitted and let go once its value is saved; a claimed
    job whose value another driver saved meanwhile is not run again. The run ends when every
    job it needs is done, by it or by another driver; its ``records`` then include the records
    other drivers appended meanwhile.

    On any exception, SIGTERM or Ctrl-C the runner is closed with ``cancel`` (its workers are
    stopped) and the exception propagates; the ledger holds every record finished before.
    """
    t0 = time.perf_counter()
    by_key = index_jobs(jobs)
    check_only(jobs, only)
    records = ledger.finished({j.key: j.fingerprint for j in jobs if j.is_record})
    needed = set() if run_nothing else work_needed(jobs, records, only)

    def output_of(need: str) -> tuple[Job, str]:
        return _output_of(by_key, need)

    shipped: dict[str, Any] = {}
    fresh: dict[str, Any] = {}  # values made by this call, shipped without a reload

    def ship(need: str) -> Any:
        dep, output = output_of(need)
        artifact = dep.outputs[output]
        if not ship_values:
            return artifact
        name = f"{dep.key}:{output}"
        if name not in shipped:
            shipped[name] = runner.put(fresh.pop(name) if name in fresh else artifact.load())
        return shipped[name]

    def ready(job: Job) -> bool:
        return all(dep.outputs[output].exists() for dep, output in map(output_of, job.needs))

    claims = JobClaims(ledger.claims_dir)
    pending: dict[Any, Job] = {}
    submitted: set[str] = set()
    done_elsewhere: set[str] = set()  # needed jobs another driver finished while this one ran
    held_elsewhere: set[str] = set()  # ready jobs another driver holds now

    def finished_elsewhere(job: Job) -> bool:
        if not job.is_record:
            return job.complete()
        found = ledger.finished({job.key: job.fingerprint})
        if job.key in found:
            records[job.key] = found[job.key]
        return job.key in found

    # Only as many jobs as the runner runs at once are handed to it: a pool queues what it is
    # given first come, first served, so a job that became ready later (a shared-weights run once
    # its source exists) would otherwise wait behind every job that was ready at the start.
    capacity = getattr(runner, "capacity", None)

    def regrow() -> bool:
        """Take ``grow()``'s list where it adds record jobs; True if it did."""
        nonlocal jobs, by_key, needed
        if grow is None:
            return False
        grown = grow()
        if {j.key for j in grown if j.is_record} <= {j.key for j in jobs if j.is_record}:
            return False
        jobs, by_key = grown, index_jobs(grown)
        needed = work_needed(jobs, records, only) | (needed & submitted)
        return True

    def submit_ready() -> None:
        held_elsewhere.clear()
        for job in jobs:
            if capacity is not None and len(pending) >= capacity:
                return
            if job.key in needed and job.key not in submitted and job.key not in done_elsewhere and ready(job):
                if not claims.claim(job.key):
                    held_elsewhere.add(job.key)
                    continue
                if finished_elsewhere(job):
                    claims.release(job.key)
                    done_elsewhere.add(job.key)
                    if job.is_record and regrow():
                        return submit_ready()  # the list changed under this loop: start it again
                    continue
                submitted.add(job.key)
                args = (*job.args, *(ship(n) for n in job.needs))
                fut = runner.submit(run_record_job if job.is_record else run_cached_job, job.fn, *args)
                pending[fut] = job

    new_keys: list[str] = []
    ran: list[str] = []
    try:
        with stop_on_sigterm():
            submit_ready()
            while pending or (held_elsewhere and wait_for_held):
                if not pending:
                    time.sleep(claim_poll_s)
                    submit_ready()
                    continue
                done = runner.wait_any(set(pending), timeout=claim_poll_s if held_elsewhere else None)
                if not done:
                    submit_ready()
                    continue
                for fut in [f for f in pending if f in done]:  # in submission order
                    job = pending.pop(fut)
                    value = runner.result(fut)
                    if job.is_record:
                        record = ledger.append(job.key, job.fingerprint, value)
                        claims.release(job.key)
                        records[job.key] = record
                        new_keys.append(job.key)
                        if on_record is not None:
                            on_record(record)
                        regrow()
                        submit_ready()
                        continue
                    value, cost = value["value"], value["cost"]
                    missing = sorted(set(job.outputs) - set(value))
                    if missing:
                        raise CampaignError(f"job {job.key!r} returned no {missing}")
                    for name, artifact in job.outputs.items():
                        artifact.save(value[name])
                        if ship_values:
                            fresh[f"{job.key}:{name}"] = value[name]
                    ledger.append_cost(job.key, cost)
                    claims.release(job.key)
                    ran.append(job.key)
                    submit_ready()
            unfinished = sorted(needed - submitted - done_elsewhere)
            left_to_others = bool(held_elsewhere) and not wait_for_held
            if unfinished and not left_to_others:
                raise CampaignError(f"jobs {unfinished[:3]} never became ready (a need that no job makes)")
    except BaseException:
        runner.close(cancel=True)
        raise
    finally:
        claims.release_all()
    runner.close()
    if not run_nothing:  # other drivers of the folder may have appended records meanwhile
        records = {**ledger.finished({j.key: j.fingerprint for j in jobs if j.is_record}), **records}
    order = {j.key: i for i, j in enumerate(jobs)}
    records = dict(sorted(records.items(), key=lambda kv: order.get(kv[0], len(order))))
    return CampaignRun(records, new_keys, ran, time.perf_counter() - t0)


def run_growing(make_jobs: Callable[[], list[Job]], *, make_runner: Callable[[], Any], ledger: Ledger,
                run_nothing: bool = False, **kwargs: Any) -> CampaignRun:
    """:func:`run_jobs` on ``make_jobs()`` with ``grow=make_jobs``: for a campaign whose later jobs
    follow from earlier records (Figure 4.5's reported cells from the cells its selection seed
    chose). The list is made again after each new record, so a job a record adds runs in its
    place in the list's order, not after the jobs listed before it. ``make_runner()`` gives the
    runner; ``kwargs`` go to :func:`run_jobs`."""
    return run_jobs(make_jobs(), runner=make_runner(), ledger=ledger, run_nothing=run_nothing,
                    grow=None if run_nothing else make_jobs, **kwargs)
