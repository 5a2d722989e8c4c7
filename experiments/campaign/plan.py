"""What a campaign has left to do, and about what it will cost, read from its ledger; runs nothing.

``python -m scripts.reproduce NAME --plan [the campaign's flags]`` prints it: how many of the
campaign's records are finished, which are missing in the order a run would make them (``--only``
narrows it as it narrows a run), the cached values (datasets, partitions) they wait for, and an
estimate per kind of record. Records of one kind are those whose keys differ only in numbers
(:func:`record_kind`: ``cell/Stairs-v0/s100/ta100/tc0.5/area8`` is ``cell/Stairs-v0/s#/ta#/
tc#/area#``); a missing record is estimated by the median cost of the finished ones of its kind
(:func:`record_cost`: their ``core_s``, else their ``wall_s``). A kind with none finished is
estimated from its like kinds (:func:`like_kinds`: the finished kinds that share its first and
last segments and differ from it in the fewest others, ``trial/stairs3-stack3/t#/options`` from
the options trials of the other rows), said as such and summed apart; a kind with no like kind
either is said to be unknown rather than guessed. Cached values are estimated the same way from
the ledger's cost log (:attr:`~experiments.campaign.ledger.Ledger.costs_path`, its ``reuse_from``
folders' logs included), where it has lines of their kind. Where some of the records an estimate
draws on were made on a machine like this one (:func:`machine_kind`: the same GPU, or a CPU whose
``auto`` precision is the same), only theirs count, and the line says so.
"""

from __future__ import annotations

import dataclasses
import os
import re
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from experiments.campaign.claims import holder
from experiments.campaign.engine import CHECKPOINT_DIR, Job, check_only, work_needed
from experiments.campaign.ledger import Ledger

SHOWN_KEYS = 8
"""Missing record keys (and cached values) listed by name; the rest are counted."""


_NUMBERED = re.compile(r"^([a-z]*)\d+(\.\d+)?$")


def record_kind(key: str) -> str:
    """``key`` with the number of every ``/``-segment that is a number, or a name and a number
    (``s100``, ``t2``, ``ta200``, ``tc0.9``, ``area8``), as ``#``: the records that differ only in seeds, trial
    numbers and thresholds are one kind, while ``Stack-v0`` or a row ``stack2-stairs3`` stay as
    they are."""
    return "/".join(_NUMBERED.sub(r"\1#", part) for part in key.split("/"))


def like_kinds(kind: str, finished: Any) -> list[str]:
    """Of the ``finished`` kinds, those most like ``kind``: the same number of segments, the same
    first and last segment, and the fewest other segments that differ (at least one; none: [])."""
    parts = kind.split("/")
    distance: dict[str, int] = {}
    for other in finished:
        theirs = other.split("/")
        if other != kind and len(theirs) == len(parts) and theirs[0] == parts[0] and theirs[-1] == parts[-1]:
            distance[other] = sum(a != b for a, b in zip(parts, theirs))
    if not distance:
        return []
    nearest = min(distance.values())
    return sorted(k for k, d in distance.items() if d == nearest)


def machine_kind(machine: Any) -> str | None:
    """What a record's costs compare across (its ``machine`` field, :func:`abstraction.compute.
    machine_description`): the GPU where it had one, else the CPU's ``auto`` precision (``"fp32 CPU"``,
    ``"bf16 CPU"``: the same fit costs several times more core-seconds without bf16 units); None where
    the record does not say."""
    if not isinstance(machine, Mapping):
        return None
    if machine.get("gpu"):
        return str(machine["gpu"])
    precision = machine.get("cpu_auto_precision")
    return None if precision is None else f"{precision} CPU"


def record_cost(record: Mapping[str, Any]) -> tuple[float, str] | None:
    """``(seconds, "core-s" or "wall-s")`` a finished record took, or None where it kept neither."""
    for field, unit in (("core_s", "core-s"), ("wall_s", "wall-s")):
        value = record.get(field)
        if isinstance(value, (int, float)) and value == value:
            return float(value), unit
    return None


@dataclass(frozen=True)
class KindEstimate:
    """The missing records of one kind and what the finished ones of that kind took."""

    kind: str
    missing: int
    finished: int
    median_s: float | None
    """Median cost of the finished records of this kind [s]; None when none kept one."""
    unit: str = "core-s"
    cached: bool = False
    """A kind of cached value (estimated from the cost log), not of record."""
    like: tuple[str, ...] = ()
    """The like kinds (:func:`like_kinds`) the estimate is from, where none of this kind finished."""
    machine: str | None = None
    """The :func:`machine_kind` of this machine, where the estimate is from records made on such
    machines only (some were); None: from every machine's."""

    def line(self) -> str:
        what = "cached " if self.cached else ""
        noun = "cached value" if self.cached else "record"
        if self.median_s is None:
            return f"  {what}{self.kind}: {self.missing} missing; no finished {noun} of this kind to estimate from"
        hours = self.missing * self.median_s / 3600
        where = f" on {self.machine} machines like this one" if self.machine else ""
        if self.like:
            return (f"  {what}{self.kind}: {self.missing} missing; no finished {noun} of this kind; the "
                    f"{self.finished} of its like kind{'s' * (len(self.like) > 1)} ({_listed(self.like)}){where} "
                    f"took a median {self.median_s:,.0f} {self.unit}, so about {hours:.1f} {self.unit[:-2]}-h")
        return (f"  {what}{self.kind}: {self.missing} missing; the {self.finished} finished{where} took a median "
                f"{self.median_s:,.0f} {self.unit}, so about {hours:.1f} {self.unit[:-2]}-h")


@dataclass(frozen=True)
class CampaignPlan:
    """A campaign's state against its job list."""

    total: int
    """Record jobs of the campaign."""
    finished: int
    """Of them, records the ledger holds (reused ones included)."""
    missing: tuple[str, ...]
    """Record keys a run would make (only those matching ``only``), in the order it submits them."""
    values: tuple[str, ...]
    """Cached jobs (datasets, fits, partitions) that must run first for them, in list order."""
    kinds: tuple[KindEstimate, ...]
    only: tuple[str, ...] = ()
    resuming: tuple[str, ...] = ()
    """Of the jobs to make, those with a checkpoint on disk (they continue from it)."""
    waiting: tuple[str, ...] = ()
    """Jobs not in the list yet, which later records will add (the driver's words, one a line)."""
    running: tuple[str, ...] = ()
    """Of the jobs to make, those a driver holds now (:mod:`experiments.campaign.claims`), each
    with its holder: ``key (pid 123 on host since ...)``."""

    def lines(self) -> list[str]:
        """The plan as console lines."""
        scope = f" matching {' '.join(self.only)}" if self.only else ""
        out = [f"plan: {self.finished} of {self.total} records finished; {len(self.missing)} to make{scope}"]
        if self.values:
            out.append(f"  first {len(self.values)} cached values: {_listed(self.values)}")
        if self.resuming:
            out.append(f"  resuming from checkpoints: {_listed(self.resuming)}")
        if self.running:
            out.append(f"  running now: {_listed(self.running)}")
        out.extend(k.line() for k in self.kinds)
        by_unit: dict[str, float] = {}
        by_like: dict[str, float] = {}
        for k in self.kinds:
            if k.median_s is not None:
                into = by_like if k.like else by_unit
                into[k.unit] = into.get(k.unit, 0.0) + k.missing * k.median_s
        unknown = sum(k.missing for k in self.kinds if k.median_s is None and not k.cached)
        unknown_values = sum(k.missing for k in self.kinds if k.median_s is None and k.cached)
        if by_unit or by_like:
            hours = lambda sums: ", ".join(f"{s / 3600:.1f} {unit[:-2]}-h" for unit, s in sums.items())
            parts = ([f"{hours(by_unit)} for the jobs of finished kinds"] if by_unit else []) + (
                [f"{hours(by_like)} for those estimated from like kinds"] if by_like else [])
            out.append("  estimate: " + ", ".join(parts)
                       + (f", {unknown} record{'s' * (unknown != 1)} of unknown cost" if unknown else "")
                       + (f", {unknown_values} cached value{'s' * (unknown_values != 1)} of unknown cost"
                          if unknown_values else ""))
        if self.missing:
            out.append(f"  next: {_listed(self.missing)}")
        out.extend(f"  later: {line}" for line in self.waiting)
        return out


def _costs_by_kind(rows: Any) -> dict[str, list[tuple[float, str, str | None]]]:
    costs: dict[str, list[tuple[float, str, str | None]]] = {}
    for row in rows:
        cost = record_cost(row)
        if cost is not None:
            costs.setdefault(record_kind(str(row.get("key"))), []).append((*cost, machine_kind(row.get("machine"))))
    return costs


def _estimates(keys: tuple[str, ...], finished: Any, cached: bool = False, others: Any = (),
               here: str | None = None) -> list[KindEstimate]:
    """Per kind of ``keys`` (in their order), the median cost of the ``finished`` records or cost
    lines of that kind; for a kind with none, of its like kinds among ``finished``, else among
    ``others`` (records of other jobs or settings). Where some of those were made on a machine of
    kind ``here`` (:func:`machine_kind`), only theirs count."""
    costs = _costs_by_kind(finished)
    pool = {**_costs_by_kind(others), **costs}
    out: list[KindEstimate] = []
    for kind in dict.fromkeys(record_kind(k) for k in keys):
        n = sum(record_kind(k) == kind for k in keys)
        like = () if costs.get(kind) else tuple(like_kinds(kind, costs) or like_kinds(kind, pool))
        done = costs.get(kind, []) or [c for other in like for c in pool[other]]
        local = [c for c in done if here is not None and c[2] == here]
        done = local or done
        unit = "core-s" if any(u == "core-s" for _, u, _ in done) else "wall-s"
        same = [s for s, u, _ in done if u == unit]
        out.append(KindEstimate(kind, n, len(same), statistics.median(same) if same else None, unit, cached,
                                like if same else (), here if local and same else None))
    return out


def _listed(keys: tuple[str, ...]) -> str:
    shown = ", ".join(keys[:SHOWN_KEYS])
    return shown + (f" and {len(keys) - SHOWN_KEYS} more" if len(keys) > SHOWN_KEYS else "")


def planner(make_jobs: Callable[[Any, Path], list[Job]], make_ledger: Callable[[Any, Path], Ledger],
            waiting: Callable[[Any, Path], list[str]] | None = None) -> Callable[[Any, Path], CampaignPlan]:
    """A driver's ``plan(config, out)`` (:attr:`~experiments.campaign.experiment.Experiment.plan`)
    from its job list and ledger: :func:`plan_jobs` with the config's ``only`` and the checkpoints
    in ``out``; ``waiting(config, out)``, where given, says which jobs later records will add."""
    def plan(config: Any, out: Path) -> CampaignPlan:
        made = plan_jobs(make_jobs(config, out), make_ledger(config, out), config.only, Path(out) / CHECKPOINT_DIR)
        return dataclasses.replace(made, waiting=tuple(waiting(config, out))) if waiting else made
    return plan


def plan_jobs(jobs: list[Job], ledger: Ledger, only: tuple[str, ...] = (),
              checkpoints: str | os.PathLike[str] | None = None, machine: str | None = None) -> CampaignPlan:
    """The plan of the campaign ``jobs`` against ``ledger`` (see the module doc); runs nothing.
    ``checkpoints``: the campaign's checkpoint folder (:data:`~experiments.campaign.engine.
    CHECKPOINT_DIR` in its ``OUT``), where a job to make that has a file named after its key
    (:func:`~experiments.campaign.engine.checkpoint_path`) is listed as resuming; a job to make
    that a driver holds now is listed as running, with its holder. Costs are estimated from the
    records of machines like ``machine`` (a :func:`machine_kind`; None: this one) where there are any."""
    from abstraction.compute import machine_description

    here = machine if machine is not None else machine_kind(machine_description())
    check_only(jobs, only)
    record_jobs = [j for j in jobs if j.is_record]
    records = ledger.finished({j.key: j.fingerprint for j in record_jobs})
    needed = work_needed(jobs, records, only)
    missing = tuple(j.key for j in record_jobs if j.key in needed)
    values = tuple(j.key for j in jobs if not j.is_record and j.key in needed)
    kinds = [*_estimates(missing, records.values(), others=ledger.all_records(), here=here),
             *_estimates(values, ledger.cached_costs(), cached=True, here=here)]
    on_disk = [p.name for p in Path(checkpoints).iterdir()] if checkpoints and Path(checkpoints).is_dir() else []
    resuming = tuple(j.key for j in jobs if j.key in needed
                     and any(name.startswith(j.key.replace("/", "_") + "_") for name in on_disk))
    running = tuple(f"{j.key} ({who})" for j in jobs if j.key in needed
                    and (who := holder(ledger.claims_dir, j.key)) is not None)
    return CampaignPlan(len(record_jobs), len(records), missing, values, tuple(kinds), tuple(only), resuming,
                        running=running)
