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

from scripts.campaign_queue import QueueEntry, QueueError, entry_command, read_queue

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
    a, b = tmp_path / "a", tmp_path / "b"
    path = _write(tmp_path, f"figure-4-5 --tiny --no-progress --out {a}\n"
                            f"table-4-1 --tiny --no-progress --out {b}\n")
    queue = _run([str(path), "--drivers", "2", "--stagger-s", "1", "--log-dir", str(tmp_path / "logs")])
    out, _ = queue.communicate(timeout=600)
    logs = {p.name: p.read_text() for p in (tmp_path / "logs").iterdir()}
    assert queue.returncode == 0, (out, logs)
    assert sorted(logs) == ["test.driver1.log", "test.driver2.log"]
    for log in logs.values():
        assert "queue: all 2 commands ended" in log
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
