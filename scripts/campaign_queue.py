"""A queue of campaigns: a committed file of ``scripts.reproduce`` commands, run in order by one or
more drivers that share their campaign folders.

    python -m scripts.reproduce queue benchmarks/campaigns/thesis.queue --drivers 2
    python -m scripts.reproduce queue benchmarks/campaigns/thesis.queue --plan
    python -m scripts.reproduce queue benchmarks/campaigns/thesis.queue --report-only

A queue file holds one command a line, an experiment name of :mod:`scripts.reproduce` and its
flags (``table-4-1 --preset settled-g --out benchmarks/results/table_4_1_settled_g``), in the
order they should run; ``#`` starts a comment and a line ending in ``\\`` goes on on the next. Each
driver runs every command in turn, each as its own process with ``--leave-held-jobs``: the
campaign engine's job claims let several drivers share a folder, each taking the next job no
other holds, and the first to run out of a command goes on to the next one, so N drivers keep N
cores busy down the whole queue. A command that fails is reported and the queue goes on; the
queue's exit status says whether any failed. SIGTERM or Ctrl-C stops the running commands (their
records so far are kept, as any campaign's) and starts no further one; running the queue again
resumes it.

A command may be capped to a number of drivers by writing ``--max-drivers N`` before its
experiment name (``--max-drivers 1 figure-4-5 ...``): a driver that finds its N slots held (a
lock per slot in ``LOG_DIR/queue_slots/``, dropped with the process that held it, as the
campaign engine's job claims are) passes it by for now and goes on down the queue, so two
campaigns of one queue can each hold one core instead of running one after the other. Once a
driver has been down the whole queue it comes back for the commands it passed by and runs them
without the cap, beside their holders, so no core idles while work is left.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import io
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.campaign import CampaignError
from experiments.campaign.claims import JobClaims
from experiments.campaign.engine import stop_on_sigterm

MAX_DRIVERS_FLAG = "--max-drivers"
"""Written before a command's experiment name: at most this many drivers run it at once."""
SLOTS_DIR = "queue_slots"
"""Inside the queue's log folder: one lock file per driver slot of a capped command."""


class QueueError(CampaignError):
    """A queue file that cannot be run (named by path and line)."""


@dataclass(frozen=True)
class QueueEntry:
    """One command of a queue file."""

    line: int
    """Line number in the file (1-based; the first line of a continued command)."""
    argv: tuple[str, ...]
    """The experiment name and its flags, as given to :func:`scripts.reproduce.main`."""
    max_drivers: int | None = None
    """At most this many drivers run the command at once (``--max-drivers N`` before its name);
    None: no cap."""

    def describe(self) -> str:
        return shlex.join(self.argv)

    def slot_keys(self) -> list[str]:
        """The lock names of the command's driver slots: its text's digest, so the same command
        shares its slots wherever it is written."""
        digest = hashlib.sha1(self.describe().encode()).hexdigest()[:16]
        return [f"{digest}.slot{k}" for k in range(self.max_drivers or 0)]


def read_queue(path: Path | str, *, check: bool = True) -> list[QueueEntry]:
    """Parse a queue file; raises :class:`QueueError` naming the file and line of a bad command.
    With ``check`` each command's flags are parsed into its campaign's config as well
    (:func:`check_entry`), so that a bad flag on the last line fails now, not hours later."""
    from scripts.experiment_names import EXPERIMENTS

    path = Path(path)
    if not path.is_file():
        raise QueueError(f"queue file {str(path)!r} does not exist")
    entries: list[QueueEntry] = []
    pending, start = "", 0
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        if not pending:
            start = number
        text = raw.rstrip()
        if text.endswith("\\"):
            pending += text[:-1] + " "
            continue
        text, pending = pending + text, ""
        try:
            argv = shlex.split(text, comments=True)
        except ValueError as exc:
            raise QueueError(f"{path}:{start}: cannot split {text.strip()!r}: {exc}") from None
        if not argv:
            continue
        max_drivers, argv = _split_max_drivers(argv, f"{path}:{start}")
        if argv[0] not in EXPERIMENTS:
            raise QueueError(f"{path}:{start}: unknown experiment {argv[0]!r}; expected one of {sorted(EXPERIMENTS)}")
        entry = QueueEntry(start, tuple(argv), max_drivers)
        if check:
            check_entry(entry, path)
        entries.append(entry)
    if pending:
        raise QueueError(f"{path}:{start}: the file ends inside a continued line")
    if not entries:
        raise QueueError(f"queue file {str(path)!r} holds no command")
    return entries


def _split_max_drivers(argv: list[str], where: str) -> tuple[int | None, list[str]]:
    """``--max-drivers N`` (or ``--max-drivers=N``) before the experiment name, and the rest."""
    head, *rest = argv
    if head.split("=", 1)[0] != MAX_DRIVERS_FLAG:
        return None, argv
    if "=" in head:
        value = head.split("=", 1)[1]
    elif rest:
        value, *rest = rest
    else:
        raise QueueError(f"{where}: {MAX_DRIVERS_FLAG} needs a number of drivers and a command after it")
    try:
        count = int(value)
    except ValueError:
        count = 0
    if count < 1:
        raise QueueError(f"{where}: {MAX_DRIVERS_FLAG} must be a whole number >= 1, got {value!r}")
    if not rest:
        raise QueueError(f"{where}: {MAX_DRIVERS_FLAG} {value} is followed by no command")
    return count, rest


def check_entry(entry: QueueEntry, path: Path | str = "<queue>") -> Any:
    """Parse ``entry``'s flags as its campaign script would (runs nothing) and return the config;
    raises :class:`QueueError` with the parser's message, naming the file and line."""
    from scripts._cli import campaign_request
    from scripts.experiment_names import resolve

    module_name, argv = resolve(entry.argv[0], list(entry.argv[1:]))
    experiment = importlib.import_module(module_name).EXPERIMENT
    said = io.StringIO()
    try:
        with contextlib.redirect_stderr(said), contextlib.redirect_stdout(said):
            return campaign_request(experiment, argv, prog=module_name).config
    except SystemExit:
        words = " ".join(line.strip(" \u2502\u256d\u256e\u2570\u256f\u2500") for line in said.getvalue().splitlines())
        words = re.sub(r"-{3,}|^error: ", " ", words.strip())
        message = " ".join(words.split())[:400] or "its flags do not parse"
        raise QueueError(f"{path}:{entry.line}: {entry.argv[0]}: {message}") from None


def entry_command(entry: QueueEntry, *, plan: bool = False, report_only: bool = False) -> list[str]:
    """The process that runs ``entry``: :mod:`scripts.reproduce` with ``--leave-held-jobs`` (so
    that drivers of one queue share its commands) and, for a plan, ``--plan``; for a report
    from the records so far (which publishes wherever the command's ``--publish`` says),
    ``--report-only``."""
    argv = list(entry.argv)
    flags = {a.split("=", 1)[0] for a in argv[1:]}
    if "--leave-held-jobs" not in flags:
        argv.append("--leave-held-jobs")
    if plan and "--plan" not in flags:
        argv.append("--plan")
    if report_only and "--report-only" not in flags:
        argv.append("--report-only")
    return [sys.executable, "-m", "scripts.reproduce", *argv]


class _Stopped(Exception):
    """SIGTERM or Ctrl-C reached the queue."""


def _child_env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _run_child(command: Sequence[str]) -> int:
    """Run ``command`` to its end and return its exit status; on SIGTERM / Ctrl-C forward SIGTERM
    to it, wait for it and raise :class:`_Stopped`."""
    child = subprocess.Popen(list(command), env=_child_env())
    try:
        return child.wait()
    except KeyboardInterrupt:
        child.send_signal(signal.SIGTERM)
        child.wait()
        raise _Stopped() from None


def take_slot(entry: QueueEntry, slots: JobClaims) -> str | None:
    """Take a free driver slot of capped ``entry`` in ``slots``: its key, or None if all are held."""
    for key in entry.slot_keys():
        if slots.claim(key):
            return key
    return None


def run_queue(entries: Sequence[QueueEntry], *, plan: bool = False, report_only: bool = False,
              command: Callable[..., list[str]] = entry_command, log: Callable[[str], None] = print,
              slots_dir: Path | str = Path("runs") / SLOTS_DIR) -> int:
    """Run ``entries`` in order, one process each; returns 0 if every one succeeded, else 1
    (130 when stopped by SIGTERM / Ctrl-C, which runs no further entry). A capped entry whose
    slots (locks in ``slots_dir``) are all held is passed by and run, without the cap, after the
    last entry."""
    failed: list[str] = []
    slots = JobClaims(slots_dir)
    passed_by: list[tuple[int, QueueEntry]] = []

    def run_one(i: int, entry: QueueEntry, how: str) -> bool:
        """Run one entry; False when the queue was stopped."""
        where = f"[{i}/{len(entries)}] line {entry.line}"
        # a command passed by and run after the last line runs uncapped, so only the first pass says its cap
        cap = "" if entry.max_drivers is None or how != "starts" or report_only else (
            f" (at most {entry.max_drivers} driver{'s' if entry.max_drivers > 1 else ''} at once)")
        doing = "plan of" if plan else "report of" if report_only else how
        log(f"queue: {where} {doing}{cap} {entry.describe()} ({time.strftime('%Y-%m-%d %H:%M')})")
        began = time.monotonic()
        try:
            status = _run_child(command(entry, plan=plan, report_only=report_only))
        except _Stopped:
            log(f"queue: {where} stopped; the queue starts no further command")
            return False
        if status != 0:
            failed.append(f"line {entry.line} (exit status {status})")
        log(f"queue: {where} ended with exit status {status} after {time.monotonic() - began:,.0f} s")
        return True

    with stop_on_sigterm():
        try:
            for i, entry in enumerate(entries, start=1):
                slot = None
                if entry.max_drivers is not None and not (plan or report_only):
                    slot = take_slot(entry, slots)
                    if slot is None:
                        log(f"queue: [{i}/{len(entries)}] line {entry.line} passed by for now: its "
                            f"{entry.max_drivers} driver slot(s) are held")
                        passed_by.append((i, entry))
                        continue
                try:
                    if not run_one(i, entry, "starts"):
                        return 130
                finally:
                    if slot is not None:
                        slots.release(slot)
            for i, entry in passed_by:
                if not run_one(i, entry, "starts, back after the last line, beside its holders:"):
                    return 130
        finally:
            slots.release_all()
    if failed:
        log(f"queue: {len(failed)} of {len(entries)} commands failed: {', '.join(failed)}")
        return 1
    log(f"queue: all {len(entries)} commands ended")
    return 0


def run_drivers(path: Path, drivers: int, log_dir: Path, *, stagger_s: float = 10.0,
                log: Callable[[str], None] = print) -> int:
    """Start ``drivers`` processes that each run the queue at ``path``, ``stagger_s`` apart, each
    appending its output to ``log_dir/<queue>.driver<i>.log``; wait for them all. Returns the
    largest exit status (130 when stopped by SIGTERM / Ctrl-C, which is passed on to them)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    children: list[subprocess.Popen[bytes]] = []
    try:
        with stop_on_sigterm():
            return _start_and_wait(path, drivers, log_dir, stagger_s, children, log)
    except KeyboardInterrupt:
        for child in children:
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
        for child in children:
            child.wait()
        log("queue: stopped; every driver was sent SIGTERM and has ended")
        return 130


def _start_and_wait(path: Path, drivers: int, log_dir: Path, stagger_s: float,
                    children: list[subprocess.Popen[bytes]], log: Callable[[str], None]) -> int:
    """Start the drivers into ``children`` (so that a stop reaches every one started) and wait."""
    for i in range(1, drivers + 1):
        if i > 1:
            time.sleep(stagger_s)  # the first driver claims its first job before the next one lists
        log_path = log_dir / f"{path.stem}.driver{i}.log"
        with open(log_path, "ab") as out:
            children.append(subprocess.Popen([sys.executable, "-m", "scripts.reproduce", "queue", str(path),
                                              "--log-dir", str(log_dir)],
                                             stdout=out, stderr=subprocess.STDOUT, env=_child_env()))
        log(f"queue: driver {i} of {drivers} (pid {children[-1].pid}) writes {log_path}")
    return max(child.wait() for child in children)


def main(argv: list[str] | None = None) -> int:
    from scripts._cli import cli_errors

    p = argparse.ArgumentParser(prog="scripts.reproduce queue", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, help="the queue file: one scripts.reproduce command a line")
    p.add_argument("--drivers", type=int, default=1,
                   help="driver processes, one per core the queue may use (default 1: run in this process)")
    p.add_argument("--log-dir", type=Path, default=Path("runs"),
                   help="where each driver appends its output (with --drivers > 1) and where the driver slots "
                        f"of capped commands are locked ({SLOTS_DIR}/; default runs)")
    p.add_argument("--stagger-s", type=float, default=10.0, help="seconds between the drivers' starts (default 10)")
    p.add_argument("--plan", action="store_true", help="run nothing: print each command's --plan in order")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: rebuild each command's report from its records so far, in order, and "
                        "publish it where the command's --publish says")
    args = p.parse_args(argv)
    with cli_errors():
        if args.drivers < 1:
            raise QueueError(f"--drivers must be >= 1, got {args.drivers!r}")
        if args.stagger_s < 0:
            raise QueueError(f"--stagger-s must be >= 0, got {args.stagger_s!r}")
        if args.plan and args.report_only:
            raise QueueError("--plan and --report-only are two ways to run nothing: give one")
        entries = read_queue(args.file)
        if args.plan or args.report_only or args.drivers == 1:
            return run_queue(entries, plan=args.plan, report_only=args.report_only,
                             log=lambda line: print(line, flush=True), slots_dir=args.log_dir / SLOTS_DIR)
        return run_drivers(args.file, args.drivers, args.log_dir, stagger_s=args.stagger_s,
                           log=lambda line: print(line, flush=True))
