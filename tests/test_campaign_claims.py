"""Several drivers on one campaign folder: a job is claimed by one driver at a time, a claim dies
with its process, every job runs once, and a driver waits for (or takes over) what another holds."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.campaign import Artifact, Job, Ledger, make_runner, read_records, run_jobs
from experiments.campaign.claims import JobClaims, holder
from experiments.campaign.config import CampaignConfig
from experiments.campaign.plan import plan_jobs

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ job functions (module level: picklable)
def _executed(out: Path, key: str) -> None:
    with open(out / "executions.log", "a") as f:  # one short O_APPEND write: lines never interleave
        f.write(f"{key} {os.getpid()}\n")


def _data(out: str, seconds: float) -> dict:
    time.sleep(seconds)
    _executed(Path(out), "data")
    return {"value": 10}


def _record(out: str, x: int, seconds: float, data=None) -> dict:
    from experiments.campaign import resolve

    time.sleep(seconds)
    _executed(Path(out), f"record/{x}")
    return {"x": x, "data": resolve(data) if data is not None else None, "pid": os.getpid()}


def _graph(out: Path, n: int = 6, seconds: float = 0.2) -> list[Job]:
    data = Job("data", _data, (str(out), 2 * seconds), outputs={"value": Artifact(out / "data.pkl")})
    return [data, *(Job(f"record/{x}", _record, (str(out), x, seconds), needs=("data",), fingerprint="v1")
                    for x in range(n))]


def _plain_graph(out: Path, n: int = 3, seconds: float = 0.0) -> list[Job]:
    return [Job(f"record/{x}", _record, (str(out), x, seconds), fingerprint="v1") for x in range(n)]


def _ledger(out: Path) -> Ledger:
    return Ledger(out / "ledger.jsonl", experiment="toy", protocol=1)


def _executions(out: Path) -> list[str]:
    path = out / "executions.log"
    return [line.split()[0] for line in path.read_text().splitlines()] if path.exists() else []


def _drive(out: str, barrier, name: str) -> None:
    """One driver: wait for the other, run the whole campaign inline, write what it saw."""
    out_path = Path(out)
    barrier.wait(timeout=60)
    run = run_jobs(_graph(out_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(out_path),
                   claim_poll_s=0.05)
    (out_path / f"{name}.json").write_text(json.dumps({"records": sorted(run.records), "new": run.new_keys,
                                                       "ran": run.ran}))


# ------------------------------------------------------------------ the claims
def test_a_claim_is_held_by_one_driver_at_a_time_and_dies_with_its_process(tmp_path):
    mine, theirs = JobClaims(tmp_path), JobClaims(tmp_path)
    assert mine.claim("cell/Stack-v0/s0") and mine.claim("cell/Stack-v0/s0")  # holding it again is fine
    assert not theirs.claim("cell/Stack-v0/s0")
    assert holder(tmp_path, "cell/Stack-v0/s0").startswith(f"pid {os.getpid()} on ")
    assert theirs.claim("cell/Stack-v0/s1")  # another job is free
    mine.release("cell/Stack-v0/s0")
    assert holder(tmp_path, "cell/Stack-v0/s0") is None
    assert theirs.claim("cell/Stack-v0/s0")
    theirs.release_all()
    assert theirs.held == ()

    # a driver that ends without letting go (killed, crashed) leaves no claim behind
    script = ("import sys; from experiments.campaign.claims import JobClaims; "
              f"c = JobClaims({str(tmp_path)!r}); assert c.claim('trial/t0'); print('held', flush=True); "
              "sys.stdin.readline()")
    child = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert child.stdout.readline().strip() == "held"
        assert not mine.claim("trial/t0")
        assert holder(tmp_path, "trial/t0").startswith(f"pid {child.pid} ")
    finally:
        child.kill()
        child.wait(timeout=30)
    assert holder(tmp_path, "trial/t0") is None
    assert mine.claim("trial/t0")
    mine.release_all()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.booleans(), st.sampled_from(["a", "b/c", "b_c", "d%2F"])),
                max_size=30))
def test_claims_agree_with_a_model_of_who_holds_what(tmp_path_factory, operations):
    """Any sequence of claims and releases by three drivers: a job is held by at most one, a claim
    succeeds exactly when the job is free or already this driver's, and ``holder`` says whether a
    job is held (keys that differ only in ``/`` against ``_`` or an escape are different jobs)."""
    folder = tmp_path_factory.mktemp("claims")
    drivers = [JobClaims(folder) for _ in range(3)]
    owner: dict[str, int] = {}
    try:
        for who, take, key in operations:
            if take:
                expected = owner.get(key, who) == who
                assert drivers[who].claim(key) is expected
                if expected:
                    owner[key] = who
            else:
                drivers[who].release(key)
                if owner.get(key) == who:
                    del owner[key]
            for k in ("a", "b/c", "b_c", "d%2F"):
                assert (holder(folder, k) is not None) is (k in owner)
            assert all(set(d.held) == {k for k, o in owner.items() if o == i} for i, d in enumerate(drivers))
    finally:
        for d in drivers:
            d.release_all()


def test_two_drivers_on_one_folder_run_every_job_once_and_both_see_every_record(tmp_path):
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(2)
    drivers = [ctx.Process(target=_drive, args=(str(tmp_path), barrier, name)) for name in ("a", "b")]
    for d in drivers:
        d.start()
    for d in drivers:
        d.join(timeout=120)
    assert all(d.exitcode == 0 for d in drivers), [d.exitcode for d in drivers]
    keys = [f"record/{x}" for x in range(6)]
    assert sorted(_executions(tmp_path)) == sorted(["data", *keys])  # each job ran exactly once
    assert sorted(r["key"] for r in read_records(tmp_path / "ledger.jsonl")) == keys
    seen = [json.loads((tmp_path / f"{name}.json").read_text()) for name in ("a", "b")]
    assert all(s["records"] == keys for s in seen)  # each driver returns the other's records too
    assert sorted(seen[0]["new"] + seen[1]["new"]) == keys
    assert sorted(seen[0]["ran"] + seen[1]["ran"]) == ["data"]
    assert all(r["data"] == 10 for r in read_records(tmp_path / "ledger.jsonl"))


def _run_in_thread(out: Path, jobs: list[Job]) -> tuple[threading.Thread, dict]:
    result: dict = {}

    def target() -> None:
        result["run"] = run_jobs(jobs, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(out),
                                 claim_poll_s=0.05)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, result


def _wait_for(condition, seconds: float = 30.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_a_driver_waits_for_a_job_another_holds_and_takes_it_over_when_let_go(tmp_path):
    other = JobClaims(_ledger(tmp_path).claims_dir)
    assert other.claim("record/1")
    thread, result = _run_in_thread(tmp_path, _plain_graph(tmp_path))
    _wait_for(lambda: sorted(_executions(tmp_path)) == ["record/0", "record/2"])
    time.sleep(0.3)  # several polls: the held job is left alone while its holder keeps it
    assert thread.is_alive() and "record/1" not in _executions(tmp_path)
    other.release("record/1")  # its holder ended without it
    thread.join(timeout=30)
    assert not thread.is_alive()
    assert sorted(_executions(tmp_path)) == ["record/0", "record/1", "record/2"]
    assert result["run"].new_keys[-1] == "record/1"


def test_a_job_another_driver_finishes_meanwhile_is_read_from_the_ledger_not_run_again(tmp_path):
    other = JobClaims(_ledger(tmp_path).claims_dir)
    assert other.claim("record/1")
    thread, result = _run_in_thread(tmp_path, _plain_graph(tmp_path))
    _wait_for(lambda: sorted(_executions(tmp_path)) == ["record/0", "record/2"])
    _ledger(tmp_path).append("record/1", "v1", {"x": 1, "by": "the other driver"})
    other.release("record/1")
    thread.join(timeout=30)
    assert not thread.is_alive()
    assert sorted(_executions(tmp_path)) == ["record/0", "record/2"]
    run = result["run"]
    assert run.new_keys == ["record/0", "record/2"]
    assert run.records["record/1"]["by"] == "the other driver"


def test_a_driver_that_leaves_held_jobs_ends_without_them_and_what_waits_for_them(tmp_path):
    """``wait_for_held=False`` (``--leave-held-jobs``): the run does what it can start and ends,
    leaving the held cached value and the records that need it; a later run does the rest."""
    other = JobClaims(_ledger(tmp_path).claims_dir)
    assert other.claim("data")  # the cached value every record/x needs
    free = [Job(f"free/{x}", _record, (str(tmp_path), 10 + x, 0.0), fingerprint="v1") for x in range(2)]
    jobs = [*_graph(tmp_path, n=3, seconds=0.0), *free]
    run = run_jobs(jobs, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                   claim_poll_s=0.05, wait_for_held=False)
    assert run.new_keys == ["free/0", "free/1"] and run.ran == []
    assert sorted(_executions(tmp_path)) == ["record/10", "record/11"]
    other.release_all()  # the holder ended without it: the next run makes it
    again = run_jobs(jobs, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                     claim_poll_s=0.05, wait_for_held=False)
    assert again.ran == ["data"] and again.new_keys == ["record/0", "record/1", "record/2"]


def test_the_plan_names_the_jobs_another_driver_is_running(tmp_path):
    other = JobClaims(_ledger(tmp_path).claims_dir)
    assert other.claim("record/2")
    plan = plan_jobs(_plain_graph(tmp_path), _ledger(tmp_path))
    assert len(plan.running) == 1 and plan.running[0].startswith(f"record/2 (pid {os.getpid()} on ")
    assert any(line.startswith("  running now: record/2 (pid") for line in plan.lines())
    other.release_all()
    assert plan_jobs(_plain_graph(tmp_path), _ledger(tmp_path)).running == ()
