"""scripts.campaign_queue: a committed file of campaign commands, read with its errors named by
line, run in order by one or more drivers that share the campaigns' folders."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.campaign.claims import JobClaims
from scripts.campaign_queue import SLOTS_DIR, QueueEntry, QueueError, entry_command, read_queue, run_queue
from scripts.campaign_queue import main as queue_main

REPO = Path(__file__).resolve().parents[1]
FIGURE_TINY_KEYS = {"reference/Stack-v0/s0", "cell/Stack-v0/s0/ta0/tc0/area1", "cell/Stack-v0/s0/ta5/tc0/area1"}
"""The records of ``figure-4-5 --tiny``."""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "test.queue"
    path.write_text(text)
    return path


def _keys(ledger: Path) -> list[str]:
    return [json.loads(line)["key"] for line in ledger.read_text().splitlines() if line.strip()]


def test_comments_blank_lines_and_continued_lines(tmp_path):
    path = _write(tmp_path, "# a comment\n\nfigure-4-5 --tiny \\\n    --out 'a b'  # the first\n"
                            "table-4-1 --tiny --rows stack2-stack3\n")
    entries = read_queue(path)
    assert entries == [QueueEntry(3, ("figure-4-5", "--tiny", "--out", "a b")),
                       QueueEntry(5, ("table-4-1", "--tiny", "--rows", "stack2-stack3"))]


@pytest.mark.parametrize("text, named", [
    ("figure-4-5 --tiny\nfigure-9-9 --tiny\n", ":2: unknown experiment 'figure-9-9'"),
    ("figure-4-5 --out 'a\n", ":1: cannot split"),
    ("figure-4-5 --tiny \\\n", ":1: the file ends inside a continued line"),
    ("# nothing\n\n", "holds no command"),
    ("figure-4-5 --tiny\nqueue other.queue\n", ":2: unknown experiment 'queue'"),
])
def test_a_bad_file_is_refused_naming_its_line(tmp_path, text, named):
    with pytest.raises(QueueError, match=named.replace("'", ".")):
        read_queue(_write(tmp_path, text), check=False)


_TOKEN = st.text(st.characters(codec="ascii", exclude_categories=("Cc",)), min_size=1, max_size=8)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["figure-4-5", "table-4-1", "figure-4-2"]), st.lists(_TOKEN, max_size=5),
                          st.integers(0, 4), st.booleans()), min_size=1, max_size=4))
def test_any_command_written_shell_style_reads_back_as_written(tmp_path_factory, commands):
    """Each command, quoted by shlex, split over lines at a token boundary, with or without a
    trailing comment, between comment and blank lines, reads back as its argv at its first line."""
    lines, expected = ["# the queue"], []
    for name, args, cut, comment in commands:
        words = [shlex.quote(w) for w in (name, *args)]
        cut = min(cut, len(words) - 1)
        expected.append(QueueEntry(len(lines) + 1, (name, *args)))
        head, tail = words[: cut + 1], words[cut + 1:]
        if tail:
            lines += [" ".join(head) + " \\", "    " + " ".join(tail)]
        else:
            lines.append(" ".join(head))
        if comment:
            lines[-1] += "  # why"
        lines.append("")
    path = tmp_path_factory.mktemp("q") / "p.queue"
    path.write_text("\n".join(lines) + "\n")
    assert read_queue(path, check=False) == expected


def test_a_driver_cap_is_read_before_the_experiment_name(tmp_path):
    path = _write(tmp_path, "--max-drivers 1 figure-4-5 --tiny\n--max-drivers=2 table-4-1 --tiny\nfigure-4-2 --tiny\n")
    assert read_queue(path, check=False) == [QueueEntry(1, ("figure-4-5", "--tiny"), 1),
                                             QueueEntry(2, ("table-4-1", "--tiny"), 2),
                                             QueueEntry(3, ("figure-4-2", "--tiny"))]
    assert len(set(read_queue(path, check=False)[1].slot_keys())) == 2


@pytest.mark.parametrize("line, said", [
    ("--max-drivers 0 figure-4-5 --tiny", "whole number >= 1, got '0'"),
    ("--max-drivers two figure-4-5 --tiny", "whole number >= 1, got 'two'"),
    ("--max-drivers 1", "followed by no command"),
    ("--max-drivers", "needs a number of drivers"),
    ("--max-drivers 1 --max-drivers 1 figure-4-5", "unknown experiment '--max-drivers'"),
])
def test_a_bad_driver_cap_is_refused_naming_its_line(tmp_path, line, said):
    with pytest.raises(QueueError, match=":2: .*" + said.replace("'", ".")):
        read_queue(_write(tmp_path, f"figure-4-5 --tiny\n{line}\n"), check=False)


def _recording_queue(tmp_path: Path, entries: list[QueueEntry]) -> tuple[int, list[str], list[str]]:
    """Run ``entries`` in this process with a command that only records which entry ran; returns
    the exit status, the experiment names in the order they ran and the log."""
    ran: list[str] = []
    said: list[str] = []

    def command(entry: QueueEntry, **modes: bool) -> list[str]:
        ran.append(entry.argv[0])
        return [sys.executable, "-c", "pass"]

    status = run_queue(entries, command=command, log=said.append, slots_dir=tmp_path / SLOTS_DIR)
    return status, ran, said


def test_a_capped_command_whose_slots_are_held_is_passed_by_and_run_after_the_last(tmp_path):
    capped = QueueEntry(1, ("figure-4-5", "--tiny"), 1)
    other = QueueEntry(2, ("table-4-1", "--tiny"))
    holder = JobClaims(tmp_path / SLOTS_DIR)  # another driver, running the capped command
    assert holder.claim(capped.slot_keys()[0])
    status, ran, said = _recording_queue(tmp_path, [capped, other])
    assert status == 0 and ran == ["table-4-1", "figure-4-5"]
    assert any("line 1 passed by for now: its 1 driver slot(s) are held" in line for line in said)
    assert any("line 1 starts, back after the last line" in line for line in said)
    holder.release_all()


def test_a_capped_command_with_a_free_slot_runs_in_order_and_frees_its_slot(tmp_path):
    capped = QueueEntry(2, ("table-4-1", "--tiny"), 2)
    other = JobClaims(tmp_path / SLOTS_DIR)
    assert other.claim(capped.slot_keys()[0])  # one of its two slots held elsewhere
    status, ran, said = _recording_queue(tmp_path, [QueueEntry(1, ("figure-4-5",)), capped])
    assert status == 0 and ran == ["figure-4-5", "table-4-1"]
    assert not any("passed by" in line for line in said)
    assert any("line 2 starts (at most 2 drivers at once) table-4-1 --tiny" in line for line in said)
    assert JobClaims(tmp_path / SLOTS_DIR).claim(capped.slot_keys()[1])  # released once it ended
    other.release_all()


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(QueueError, match="nope.queue"):
        read_queue(tmp_path / "nope.queue")


@pytest.mark.parametrize("line, said", [
    ("table-4-1 --tiny --rows nope", "unknown row 'nope'"),
    ("figure-4-5 --tiny --frobnicate 3", "--frobnicate"),
])
def test_a_bad_flag_is_found_before_anything_runs(tmp_path, line, said):
    path = _write(tmp_path, f"figure-4-5 --tiny\n{line}\n")
    with pytest.raises(QueueError, match=f":2: .*{said}"):
        read_queue(path)
    read_queue(path, check=False)  # the file itself parses


def test_every_command_shares_held_jobs_and_a_plan_adds_plan():
    entry = QueueEntry(1, ("figure-4-5", "--tiny", "--leave-held-jobs"))
    assert entry_command(entry)[1:] == ["-m", "scripts.reproduce", "figure-4-5", "--tiny", "--leave-held-jobs"]
    assert entry_command(QueueEntry(1, ("figure-4-5",)), plan=True)[-2:] == ["--leave-held-jobs", "--plan"]


def test_the_committed_queues_parse_into_their_configs():
    queues = sorted((REPO / "benchmarks" / "campaigns").glob("*.queue"))
    assert queues
    for queue in queues:
        assert read_queue(queue)


def _run(args: list[str], **kwargs) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.Popen([sys.executable, "-m", "scripts.reproduce", "queue", *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs)


def test_two_drivers_run_every_job_of_the_queue_once(tmp_path):
    """... also where a capped command's slot is held elsewhere throughout: both drivers pass it
    by, run the other, and come back to it."""
    a, b = tmp_path / "a", tmp_path / "b"
    path = _write(tmp_path, f"--max-drivers 1 figure-4-5 --tiny --no-progress --out {a}\n"
                            f"table-4-1 --tiny --no-progress --out {b}\n")
    holder = JobClaims(tmp_path / "logs" / SLOTS_DIR)
    assert holder.claim(read_queue(path, check=False)[0].slot_keys()[0])
    queue = _run([str(path), "--drivers", "2", "--stagger-s", "1", "--log-dir", str(tmp_path / "logs")])
    out, _ = queue.communicate(timeout=600)
    holder.release_all()
    logs = {p.name: p.read_text() for p in (tmp_path / "logs").iterdir() if p.is_file()}
    assert queue.returncode == 0, (out, logs)
    assert sorted(logs) == ["test.driver1.log", "test.driver2.log"]
    for log in logs.values():
        assert "queue: all 2 commands ended" in log
        assert "line 1 passed by for now" in log and log.index("line 2 starts") < log.index("line 1 starts")
    cells, trials = _keys(a / "cells.jsonl"), _keys(b / "trials.jsonl")
    assert set(cells) == FIGURE_TINY_KEYS and len(trials) == 3  # every record of both campaigns ...
    assert len(set(cells)) == len(cells) and len(set(trials)) == len(trials)  # ... made once


def test_a_failing_command_is_reported_and_the_queue_goes_on(tmp_path):
    blocked, b = tmp_path / "blocked", tmp_path / "b"
    blocked.write_text("a file where the campaign wants its folder")
    path = _write(tmp_path, f"figure-4-5 --tiny --no-progress --out {blocked}\n"
                            f"figure-4-5 --tiny --no-progress --out {b}\n")
    queue = _run([str(path)])
    out, _ = queue.communicate(timeout=600)
    assert queue.returncode == 1, out
    assert "1 of 2 commands failed: line 1" in out
    assert set(_keys(b / "cells.jsonl")) == FIGURE_TINY_KEYS


def _sigterm_once_started(queue: subprocess.Popen, marker: str, count: int) -> str:
    """Send SIGTERM a second after ``count`` lines of the queue's output hold ``marker``; return
    the rest of its output once it has ended."""
    assert queue.stdout is not None
    seen = 0
    for line in queue.stdout:
        seen += marker in line
        if seen == count:
            break
    time.sleep(1.0)
    queue.send_signal(signal.SIGTERM)
    return queue.communicate(timeout=120)[0]


def _left_in_session(queue: subprocess.Popen) -> list[str]:
    """Processes still alive in the session the queue was started in (its own)."""
    return subprocess.run(["pgrep", "-s", str(queue.pid)], capture_output=True, text=True).stdout.split()


def test_sigterm_stops_the_running_command_and_starts_no_other(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    path = _write(tmp_path, f"figure-4-5 --tiny --no-progress --out {a}\n"
                            f"figure-4-5 --tiny --no-progress --out {b}\n")
    queue = _run([str(path)], start_new_session=True)
    rest = _sigterm_once_started(queue, "[1/2] line 1 starts", 1)
    assert queue.returncode == 130, rest
    assert "stopped; the queue starts no further command" in rest
    assert not b.exists()
    assert _left_in_session(queue) == []  # the command it ran ended with it


def test_sigterm_to_the_queue_stops_every_driver_and_their_commands(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    path = _write(tmp_path, f"figure-4-5 --tiny --no-progress --out {a}\n"
                            f"figure-4-5 --tiny --no-progress --out {b}\n")
    queue = _run([str(path), "--drivers", "2", "--stagger-s", "0", "--log-dir", str(tmp_path / "logs")],
                 start_new_session=True)
    rest = _sigterm_once_started(queue, "queue: driver", 2)
    assert queue.returncode == 130, rest
    assert "every driver was sent SIGTERM and has ended" in rest
    assert _left_in_session(queue) == []
    assert not (b / "cells.jsonl").exists() or len(_keys(b / "cells.jsonl")) < len(FIGURE_TINY_KEYS)


def test_a_plan_names_each_commands_cap(tmp_path):
    said: list[str] = []
    entries = [QueueEntry(1, ("figure-4-5", "--tiny"), 1), QueueEntry(3, ("table-4-1", "--tiny"))]
    status = run_queue(entries, plan=True, command=lambda entry, **modes: [sys.executable, "-c", "pass"],
                       log=said.append, slots_dir=tmp_path / SLOTS_DIR)
    assert status == 0
    assert any("line 1 plan of (at most 1 driver at once) figure-4-5 --tiny" in line for line in said)
    assert any("line 3 plan of table-4-1 --tiny" in line for line in said)


def test_a_report_only_queue_reports_every_command_in_order_whatever_its_cap(tmp_path, capsys):
    capped = QueueEntry(1, ("figure-4-5", "--tiny"), 1)
    holder = JobClaims(tmp_path / SLOTS_DIR)  # a driver holds the capped command's one slot
    assert holder.claim(capped.slot_keys()[0])
    said: list[str] = []
    asked: list[dict[str, bool]] = []

    def command(entry: QueueEntry, **modes: bool) -> list[str]:
        asked.append(modes)
        return [sys.executable, "-c", "pass"]

    entries = [capped, QueueEntry(2, ("table-4-1", "--tiny"))]
    assert run_queue(entries, report_only=True, command=command, log=said.append, slots_dir=tmp_path / SLOTS_DIR) == 0
    assert [line.split(" ")[3] for line in said if " report of " in line] == ["1", "2"]  # in order, none passed by
    assert not any("passed by" in line or "at most" in line for line in said)
    assert asked == [{"plan": False, "report_only": True}] * 2
    assert entry_command(capped, report_only=True)[-2:] == ["--leave-held-jobs", "--report-only"]
    holder.release_all()
    with pytest.raises(SystemExit):
        queue_main([str(_write(tmp_path, "figure-4-5 --tiny\n")), "--plan", "--report-only"])
    assert "give one" in capsys.readouterr().err
