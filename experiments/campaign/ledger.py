"""The append-only ledger of a campaign's finished jobs, and the fingerprints that key it.

One JSON line per finished job, written only by the driver (:func:`experiments.results.append_jsonl`:
flushed and fsynced, a torn last line is closed before the next append and skipped on reading).
Every record carries its job ``key``, the ``fingerprint`` of the settings its value depends on,
the ``experiment`` it belongs to, that experiment's ``protocol`` version and the project
``commit`` that made it. Reading refuses, with a one-line error, a record of another experiment,
of another protocol version (unless asked to keep them) or of one of this campaign's jobs made
with other settings, so results of different protocols are never mixed into one mean.

A ledger may also *reuse* the records of other campaign folders of the same experiment
(``reuse_from``): a job this ledger lacks counts as finished where another ledger holds it with
the same key and fingerprint (e.g. a column that changes only g reuses the DQN-from-scratch runs
of the main campaign, whose fingerprints do not depend on g). Reused records are read, never
copied, and carry ``reused_from``; records there with other fingerprints are simply not reused.

Beside it, ``{ledger}.costs.jsonl`` (:attr:`Ledger.costs_path`) logs what each cached value (a
dataset, a partition) took to make: one line per finished cached job with its ``key``,
``wall_s``, ``core_s`` and ``machine`` (with ``resumed: true`` where the job resumed from its
checkpoint and its value said what the sessions before spent, which the two times then include:
:data:`~experiments.campaign.engine.EARLIER_COST`). It is read only by ``--plan``, to estimate the cached
values a campaign still needs (:mod:`experiments.campaign.plan`); nothing else depends on it.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path
from typing import Any

from experiments.campaign.claims import CLAIMS_DIR
from experiments.campaign.config import CampaignError
from experiments.results import append_jsonl
from sim.config_fields import config_values

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def fingerprint(obj: Any) -> str:
    """Short hash of a JSON-able ``obj``: what a cached or recorded value was made with."""
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def jsonable(config: Any) -> Any:
    """A dataclass as plain JSON values (for fingerprints and logs); fields added since records
    were made and marked :data:`~sim.config_fields.OMIT_AT_DEFAULT` are left out at their defaults."""
    return json.loads(json.dumps(config_values(config), default=str))


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """Every readable JSON line of ``path`` (none if it does not exist; a torn line is skipped)."""
    path = Path(path)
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


def project_commit() -> str:
    """The project's git commit (``-dirty`` when tracked files differ from it; ``unknown``
    outside a git checkout)."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--"], cwd=PROJECT_ROOT,
                               capture_output=True, timeout=10).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def _costs_path(ledger_path: Path) -> Path:
    """The cost log beside the ledger file ``ledger_path`` (``trials.jsonl`` -> ``trials.costs.jsonl``)."""
    return ledger_path.with_name(f"{ledger_path.stem}.costs.jsonl")


class Ledger:
    """The append-only record file of one experiment's campaign.

    Args:
        path: the JSONL file (created on the first append).
        experiment: the experiment's name (``figure_4_5``, ``table_4_1``, ...).
        protocol: the experiment's protocol version; bump it when a change to the code changes
            what a record means.
        keep_other_protocols: reuse records of another protocol version instead of refusing them.
        reuse_from: other ledger files of this experiment whose records of the same job and
            fingerprint count as finished here (read, not copied).
    """

    def __init__(self, path: str | Path, *, experiment: str, protocol: int,
                 keep_other_protocols: bool = False, reuse_from: tuple[str | Path, ...] = ()) -> None:
        self.path = Path(path)
        self.experiment = experiment
        self.protocol = int(protocol)
        self.keep_other_protocols = keep_other_protocols
        self.reuse_from = tuple(Path(r) for r in reuse_from)
        for other in self.reuse_from:
            if not other.is_file():
                raise CampaignError(f"no ledger to reuse records from at {other}")
            if other.resolve() == self.path.resolve():
                raise CampaignError(f"{other} is this campaign's own ledger; reuse_from names other folders")
        self.commit = project_commit()  # now: the code this campaign runs, not a later checkout's

    @classmethod
    def in_folder(cls, out: str | Path, file: str, config: Any, *, experiment: str, protocol: int) -> Ledger:
        """The ledger ``file`` of the campaign folder ``out``, reading as ``config`` (a
        :class:`~experiments.campaign.config.CampaignConfig`) says: other protocols kept or not,
        and the same file in each of its ``reuse_from`` folders."""
        return cls(Path(out) / file, experiment=experiment, protocol=protocol,
                   keep_other_protocols=config.keep_other_protocols,
                   reuse_from=tuple(Path(d) / file for d in config.reuse_from))

    def _check(self, path: Path, record: dict[str, Any]) -> None:
        experiment = record.get("experiment")
        if experiment != self.experiment:
            raise CampaignError(f"{path} holds records of experiment {experiment!r}, not "
                                f"{self.experiment!r}; use another --out")
        protocol = record.get("protocol")
        if protocol != self.protocol and not self.keep_other_protocols:
            raise CampaignError(f"{path} holds {self.experiment} records of protocol {protocol!r}, this "
                                f"code is protocol {self.protocol}; use another --out, delete the "
                                f"file, or pass --keep-other-protocols to reuse them")

    def finished(self, fingerprints: dict[str, str]) -> dict[str, dict[str, Any]]:
        """Records of the jobs in ``fingerprints`` (job key -> fingerprint), by key.

        Raises :class:`CampaignError` for a record of another experiment, of another protocol
        version (unless ``keep_other_protocols``), or of one of these jobs with another
        fingerprint. Records of jobs not asked for (other rows, other seeds) are left alone.
        Jobs this ledger lacks are then looked up in ``reuse_from``, in order: the first record
        with the same key and fingerprint is returned, with ``reused_from`` set to its file.
        """
        done: dict[str, dict[str, Any]] = {}
        for record in read_records(self.path):
            self._check(self.path, record)
            key = record.get("key")
            if key not in fingerprints:
                continue
            if record.get("fingerprint") != fingerprints[key]:
                raise CampaignError(f"{self.path} holds {key} made with other settings (fingerprint "
                                    f"{record.get('fingerprint')!r}, this run {fingerprints[key]!r}); use "
                                    f"another --out or delete the file")
            done[key] = record
        for other in self.reuse_from:
            for record in read_records(other):
                self._check(other, record)
                key = record.get("key")
                if key in fingerprints and key not in done and record.get("fingerprint") == fingerprints[key]:
                    done[key] = {**record, "reused_from": str(other)}
        return done

    @property
    def claims_dir(self) -> Path:
        """Where the drivers of this ledger's folder claim its jobs (:mod:`experiments.campaign.claims`)."""
        return self.path.parent / CLAIMS_DIR

    @property
    def costs_path(self) -> Path:
        """The log of what this campaign's cached values took to make (see the module doc)."""
        return _costs_path(self.path)

    def append_cost(self, key: str, cost: dict[str, Any]) -> None:
        """Log what the cached job ``key`` took (``wall_s``, ``core_s``, ``machine``)."""
        append_jsonl(self.costs_path, {"key": key, "experiment": self.experiment, "commit": self.commit, **cost})

    def cached_costs(self) -> list[dict[str, Any]]:
        """The cost lines of this ledger's log and of its ``reuse_from`` folders' logs (where
        they have one): estimates, so other settings' costs count too."""
        lines: list[dict[str, Any]] = []
        for ledger_path in (self.path, *self.reuse_from):
            lines.extend(r for r in read_records(_costs_path(ledger_path)) if r.get("experiment") == self.experiment)
        return lines

    def all_records(self) -> list[dict[str, Any]]:
        """Every record of this experiment in this ledger and its ``reuse_from`` ledgers, whatever
        its job or fingerprint: for estimates only, where other settings' costs count too."""
        return [r for path in (self.path, *self.reuse_from) for r in read_records(path)
                if r.get("experiment") == self.experiment]

    def append(self, key: str, fingerprint: str, value: dict[str, Any]) -> dict[str, Any]:
        """Append one finished job's ``value`` with the engine's fields; returns the record."""
        record = {"key": key, "fingerprint": fingerprint, "experiment": self.experiment,
                  "protocol": self.protocol, "commit": self.commit, **value}
        append_jsonl(self.path, record)
        return record
