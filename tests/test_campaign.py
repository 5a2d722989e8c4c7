"""The campaign engine: the ledger's checks, the stage graph's order and resume, and a real
campaign stopped by SIGTERM that leaves no worker behind and resumes to the same records."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.campaign import Artifact, CampaignError, Job, Ledger, make_runner, read_records, run_jobs
from experiments.campaign.config import CampaignConfig

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ job functions (module level: picklable)
def _square(x):
    return {"value": x * x}


def _record_of(x, square):
    from experiments.campaign import resolve

    return {"x": x, "square": resolve(square), "pid": os.getpid()}


def _plain(x):
    return {"x": x}


def _listed(x):
    return [x]


def _resumed_square(x):
    from experiments.campaign import EARLIER_COST

    return {"value": x * x, EARLIER_COST: {"wall_s": 1000.0, "core_s": 800.0}}


def _fails(x):
    raise RuntimeError(f"job {x} failed")


def _graph(out: Path) -> list[Job]:
    jobs = []
    for x in range(3):
        jobs.append(Job(f"square/{x}", _square, (x,), outputs={"value": Artifact(out / f"sq{x}.pkl")}))
        jobs.append(Job(f"record/{x}", _record_of, (x,), needs=(f"square/{x}",), fingerprint="v1"))
    jobs.append(Job("plain", _plain, (7,), fingerprint="v1"))
    return jobs


def _ledger(out: Path, protocol: int = 1, **kw) -> Ledger:
    return Ledger(out / "ledger.jsonl", experiment="toy", protocol=protocol, **kw)


def test_stage_graph_runs_dependencies_first_and_resumes_with_nothing_to_do(tmp_path):
    seen = []
    run = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                   on_record=lambda r: seen.append(r["key"]))
    assert sorted(run.new_keys) == ["plain", "record/0", "record/1", "record/2"]
    assert sorted(run.ran) == ["square/0", "square/1", "square/2"]
    assert [run.records[f"record/{x}"]["square"] for x in range(3)] == [0, 1, 4]
    # one job at a time, the first ready one in list order: each record right after its input
    assert seen == ["record/0", "record/1", "record/2", "plain"]
    records = read_records(tmp_path / "ledger.jsonl")
    assert {r["experiment"] for r in records} == {"toy"} and {r["protocol"] for r in records} == {1}
    assert all(r["commit"] for r in records)
    again = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    assert again.new_keys == [] and again.ran == [] and len(again.records) == 4


def test_a_lost_artifact_is_remade_only_where_a_record_still_needs_it(tmp_path):
    run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    (tmp_path / "sq1.pkl").unlink()
    again = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    assert again.ran == []  # every record is in the ledger: nothing needs square/1
    lines = (tmp_path / "ledger.jsonl").read_text().splitlines()
    (tmp_path / "ledger.jsonl").write_text("\n".join(line for line in lines if '"record/1"' not in line) + "\n")
    third = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=1)), ledger=_ledger(tmp_path))
    assert third.ran == ["square/1"] and third.new_keys == ["record/1"]
    assert third.records["record/1"]["square"] == 1
    assert third.records["record/1"]["pid"] != os.getpid()  # it ran in a pool worker


def test_every_record_says_which_machine_made_it(tmp_path):
    from abstraction.compute import machine_description

    here = machine_description()
    assert here["cpu"] and here["cpus"] >= 1 and here["cpu_auto_precision"] in ("fp32", "bf16")
    assert here["cpu_auto_precision"] == ("bf16" if here["cpu_bf16_units"] else "fp32")
    for workers in (0, 1):  # inline and in a pool worker, where the job itself ran
        out = tmp_path / str(workers)
        run = run_jobs(_graph(out), runner=make_runner(CampaignConfig(workers=workers)), ledger=_ledger(out))
        assert all(r["machine"] == here for r in run.records.values())
        assert all(r["machine"] == here for r in read_records(out / "ledger.jsonl"))
    with pytest.raises(CampaignError, match="returns a dict.*list"):
        run_jobs([Job("bad", _listed, (1,), fingerprint="v1")], runner=make_runner(CampaignConfig(workers=0)),
                 ledger=_ledger(tmp_path / "bad"))


def test_ledger_refuses_other_protocols_settings_and_experiments(tmp_path):
    run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    with pytest.raises(CampaignError, match=r"protocol 1, this code is protocol 2") as info:
        run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path, 2))
    assert "\n" not in str(info.value)
    kept = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)),
                    ledger=_ledger(tmp_path, 2, keep_other_protocols=True))
    assert kept.new_keys == [] and kept.records["plain"]["protocol"] == 1
    changed = [Job(j.key, j.fn, j.args, j.needs, j.outputs, "v2" if j.is_record else "") for j in _graph(tmp_path)]
    with pytest.raises(CampaignError, match="other settings"):
        run_jobs(changed, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    other = Ledger(tmp_path / "ledger.jsonl", experiment="another", protocol=1)
    with pytest.raises(CampaignError, match="'toy', not 'another'"):
        other.finished({})


def test_a_ledger_reuses_another_folders_records_of_the_same_settings_only(tmp_path):
    """reuse_from: a job another folder holds with the same key and fingerprint is not run again
    (its record comes back marked, this ledger's file is not written); other settings are run."""
    main, column = tmp_path / "main", tmp_path / "column"
    main.mkdir()
    column.mkdir()
    run_jobs(_graph(main), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(main))
    # the column changes "record/1" and "plain" (another fingerprint) and shares the rest
    graph = [Job(j.key, j.fn, j.args, j.needs, {k: Artifact(column / a.path.name) for k, a in j.outputs.items()},
                 "v2" if j.key in ("record/1", "plain") else j.fingerprint) for j in _graph(main)]
    reusing = _ledger(column, reuse_from=(main / "ledger.jsonl",))
    run = run_jobs(graph, runner=make_runner(CampaignConfig(workers=0)), ledger=reusing)
    assert sorted(run.new_keys) == ["plain", "record/1"]
    assert sorted(run.ran) == ["square/1"]  # the reused records' inputs are not recomputed
    assert run.records["record/0"]["reused_from"] == str(main / "ledger.jsonl")
    assert "reused_from" not in run.records["record/1"]
    assert sorted(r["key"] for r in read_records(column / "ledger.jsonl")) == ["plain", "record/1"]
    with pytest.raises(CampaignError, match="no ledger to reuse records from at .*nosuch"):
        _ledger(column, reuse_from=(tmp_path / "nosuch.jsonl",))
    with pytest.raises(CampaignError, match="own ledger"):
        _ledger(column, reuse_from=(column / "ledger.jsonl",))
    other = Ledger(column / "ledger.jsonl", experiment="another", protocol=1, reuse_from=(main / "ledger.jsonl",))
    (column / "ledger.jsonl").unlink()
    with pytest.raises(CampaignError, match="'toy', not 'another'"):
        other.finished({"plain": "v1"})  # a reused folder of another experiment is refused too


def test_a_folder_reads_the_cached_values_of_its_reuse_from_folders_and_writes_only_its_own(tmp_path):
    """Artifact.in_folder: a cached value missing here is read from the same file in a reused
    folder (its job does not run again); one missing everywhere is made here, never there."""
    main, column = tmp_path / "main", tmp_path / "column"
    main.mkdir()
    run_jobs(_graph(main), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(main))
    (main / "sq2.pkl").unlink()
    made_there = sorted(p.name for p in main.iterdir())
    graph = [Job(j.key, j.fn, j.args, j.needs,
                 {k: Artifact.in_folder(column, a.path.name, a.codec, (main,)) for k, a in j.outputs.items()},
                 "v2" if j.is_record else "") for j in _graph(main)]  # new records, same cached values
    run = run_jobs(graph, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(column))
    assert sorted(run.ran) == ["square/2"]
    assert [run.records[f"record/{x}"]["square"] for x in range(3)] == [0, 1, 4]
    assert sorted(p.name for p in column.iterdir()) == ["claims", "ledger.costs.jsonl", "ledger.jsonl", "sq2.pkl"]
    assert sorted(p.name for p in main.iterdir()) == made_there
    lost = Artifact.in_folder(column, "nothing.pkl", reuse_from=(main,))
    assert not lost.exists()
    with pytest.raises(CampaignError, match=r"nothing\.pkl is missing \(and so are its copies .*main"):
        lost.load()
    for bad in ("../sq0.pkl", str(main / "sq0.pkl")):
        with pytest.raises(CampaignError, match="inside its campaign folder"):
            Artifact.in_folder(column, bad)


def test_bad_graphs_are_refused_and_a_failing_job_keeps_the_finished_records(tmp_path):
    with pytest.raises(CampaignError, match="nosuch"):
        run_jobs([Job("a", _plain, (1,), needs=("nosuch",))], runner=make_runner(CampaignConfig(workers=0)),
                 ledger=_ledger(tmp_path))
    with pytest.raises(CampaignError, match="share the key 'a'"):
        run_jobs([Job("a", _plain, (1,)), Job("a", _plain, (2,))], runner=make_runner(CampaignConfig(workers=0)),
                 ledger=_ledger(tmp_path))
    with pytest.raises(RuntimeError, match="job 2 failed"):
        run_jobs([Job("a", _plain, (1,)), Job("b", _fails, (2,))], runner=make_runner(CampaignConfig(workers=0)),
                 ledger=_ledger(tmp_path))
    assert [r["key"] for r in read_records(tmp_path / "ledger.jsonl")] == ["a"]


# ------------------------------------------------------------------ a real campaign, stopped by SIGTERM
def _children(pid: int) -> set[int]:
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.add(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


SWEEP = ["-m", "scripts.grid_search", "--tiny", "--no-progress", "--seeds", "2", "--size-thresholds", "0,5"]


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads worker processes from /proc (Linux)")
def test_sigterm_stops_the_workers_and_the_campaign_resumes_to_the_same_records(tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONPATH": str(ROOT)}
    stopped = tmp_path / "stopped"
    driver = subprocess.Popen([sys.executable, *SWEEP, "--workers", "2", "--out", str(stopped)], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    ledger = stopped / "cells.jsonl"
    deadline = time.monotonic() + 240
    workers: set[int] = set()
    while time.monotonic() < deadline and driver.poll() is None:
        workers |= _children(driver.pid)
        if ledger.exists() and ledger.read_text().count("\n") >= 1 and len(workers) >= 2:
            break
        time.sleep(0.2)
    assert driver.poll() is None, "the campaign finished before it could be stopped"
    workers |= _children(driver.pid)
    driver.send_signal(signal.SIGTERM)
    driver.wait(timeout=20)
    assert driver.returncode != 0
    gone_by = time.monotonic() + 10
    while time.monotonic() < gone_by and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not [p for p in workers if _alive(p)], "a worker survived its driver"
    partial = read_records(ledger)  # readable, every line whole
    assert 1 <= len(partial) < 6  # 2 references + 4 cells
    subprocess.run([sys.executable, *SWEEP, "--workers", "2", "--out", str(stopped)], cwd=ROOT, env=env,
                   check=True, capture_output=True, timeout=300)
    whole = tmp_path / "whole"
    subprocess.run([sys.executable, *SWEEP, "--workers", "0", "--out", str(whole)], cwd=ROOT, env=env,
                   check=True, capture_output=True, timeout=300)

    def values(path: Path) -> dict[str, object]:
        keep = ("mean_reward", "success_rate", "num_sa_blocks", "num_state_blocks", "random", "scripted")
        return {r["key"]: {k: r.get(k) for k in keep} for r in read_records(path)}

    resumed = values(ledger)
    assert len(resumed) == 6 and resumed == values(whole / "cells.jsonl")
    assert json.loads((stopped / "grid_search.json").read_text())["run"]["skipped_cells"] >= 0


def test_run_nothing_reports_what_the_ledger_holds(tmp_path):
    run_jobs(_graph(tmp_path)[:2], runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    report = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                      run_nothing=True)
    assert report.new_keys == [] and report.ran == [] and list(report.records) == ["record/0"]


def test_only_runs_the_matching_records_and_what_they_need_then_the_rest_resumes(tmp_path):
    first = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                     only=("record/1", "pl*"))
    assert sorted(first.new_keys) == ["plain", "record/1"] and first.ran == ["square/1"]
    rest = run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    assert sorted(rest.new_keys) == ["record/0", "record/2"] and sorted(rest.ran) == ["square/0", "square/2"]
    with pytest.raises(CampaignError, match="'trial/\\*' matches no record job"):
        run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                 only=("trial/*",))
    with pytest.raises(CampaignError, match="'square/0' matches no record job"):  # a cached job is no record
        run_jobs(_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
                 only=("square/0",))


def test_a_job_ready_later_runs_before_lower_priority_jobs_ready_earlier(tmp_path):
    """With one worker, a record whose cached input appears mid-run goes next, not behind every
    job that was ready at the start."""
    jobs = [Job("square/0", _square, (0,), outputs={"value": Artifact(tmp_path / "sq0.pkl")}),
            Job("record/0", _record_of, (0,), needs=("square/0",), fingerprint="v1")]
    jobs += [Job(f"plain/{i}", _plain, (i,), fingerprint="v1") for i in range(4)]
    seen = []
    run_jobs(jobs, runner=make_runner(CampaignConfig(workers=1)), ledger=_ledger(tmp_path),
             on_record=lambda r: seen.append(r["key"]))
    assert seen[0] == "record/0" and sorted(seen[1:]) == [f"plain/{i}" for i in range(4)]


# ------------------------------------------------------------------ the plan
def _costly(x):
    return {"x": x, "core_s": 100.0 * (x + 1)}


def _costed_graph(out: Path) -> list[Job]:
    jobs = [Job(f"cell/s{x}/ta{t}", _costly, (x,), fingerprint="v1") for x in range(3) for t in (10, 200)]
    jobs.append(Job("square/0", _square, (0,), outputs={"value": Artifact(out / "sq0.pkl")}))
    jobs.append(Job("record/0", _record_of, (0,), needs=("square/0",), fingerprint="v1"))
    return jobs


def test_a_kind_with_none_finished_is_estimated_from_its_like_kinds_and_summed_apart(tmp_path):
    from experiments.campaign.plan import like_kinds, plan_jobs

    finished = ["trial/stack2-stack3/t#/options", "trial/stack3-stairs3/t#/options", "trial/dqn/stack3/t#",
                "trial/stack2-stack3/t#/dqn_shared_weights"]
    assert like_kinds("trial/stairs3-stack3/t#/options", finished) == finished[:2]  # the options of other rows
    assert like_kinds("trial/dqn/two_stacks4/t#", finished) == ["trial/dqn/stack3/t#"]
    assert like_kinds("reference/Stack-v0/s#", finished) == []  # nothing shares its first and last segments

    def graph() -> list[Job]:
        jobs = [Job(f"trial/{row}/t{t}/options", _costly, (t,), fingerprint="v1") for row in ("a", "b") for t in (0, 1)]
        return jobs + [Job("other/0", _costly, (5,), fingerprint="v1")]

    run_jobs(graph(), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path), only=("trial/a/*",))
    plan = plan_jobs(graph(), _ledger(tmp_path))
    row_b, other = plan.kinds
    assert (row_b.kind, row_b.missing, row_b.finished, row_b.median_s) == ("trial/b/t#/options", 2, 2, 150.0)
    assert row_b.like == ("trial/a/t#/options",) and other.median_s is None and other.like == ()
    text = "\n".join(plan.lines())
    from abstraction.compute import machine_description
    from experiments.campaign.plan import machine_kind

    here = machine_kind(machine_description())  # the engine's records say which machine made them
    assert ("trial/b/t#/options: 2 missing; no finished record of this kind; the 2 of its like kind "
            f"(trial/a/t#/options) on {here} machines like this one took a median 150 core-s, so about 0.1 "
            "core-h") in text
    assert "estimate: 0.1 core-h for those estimated from like kinds, 1 record of unknown cost" in text
    # a campaign of other jobs in the same ledger (here: without row a) estimates from that one's records too
    alone = plan_jobs([j for j in graph() if not j.key.startswith("trial/a/")], _ledger(tmp_path))
    assert alone.finished == 0 and alone.kinds[0].like == ("trial/a/t#/options",) and alone.kinds[0].median_s == 150.0


def test_a_resumed_cached_job_logs_its_earlier_sessions_cost_and_saves_only_its_outputs(tmp_path):
    """A partition resumed from its checkpoint knows what its earlier sessions spent (OPI keeps it):
    the cost log counts the whole job, so --plan does not estimate the next ones from the last part."""
    import pickle

    jobs = [Job("square/3", _resumed_square, (3,), outputs={"value": Artifact(tmp_path / "sq3.pkl")}),
            Job("record/3", _record_of, (3,), needs=("square/3",), fingerprint="v1"),
            *[j for j in _graph(tmp_path) if j.key in ("square/0", "record/0")]]
    run = run_jobs(jobs, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path))
    assert run.records["record/3"]["square"] == 9
    with open(tmp_path / "sq3.pkl", "rb") as f:
        assert pickle.load(f) == 9  # the cost is not an output
    logged = {r["key"]: r for r in read_records(tmp_path / "ledger.costs.jsonl")}
    assert logged["square/3"]["resumed"] is True
    assert logged["square/3"]["core_s"] >= 800.0 and logged["square/3"]["wall_s"] >= 1000.0
    assert "resumed" not in logged["square/0"] and logged["square/0"]["core_s"] < 800.0


def test_the_plan_lists_what_a_run_would_make_and_estimates_it_from_finished_records_of_its_kind(tmp_path):
    from experiments.campaign.plan import plan_jobs, record_kind

    assert record_kind("cell/Stairs-v0/s100/ta100/tc0.5/area8") == "cell/Stairs-v0/s#/ta#/tc#/area#"
    assert record_kind("trial/stack2-stairs3/t2/options") == "trial/stack2-stairs3/t#/options"
    run_jobs(_costed_graph(tmp_path), runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(tmp_path),
             only=("cell/s0/*", "cell/s1/*"))
    before = read_records(tmp_path / "ledger.jsonl")
    plan = plan_jobs(_costed_graph(tmp_path), _ledger(tmp_path))
    assert (plan.total, plan.finished) == (7, 4)
    assert plan.missing == ("cell/s2/ta10", "cell/s2/ta200", "record/0")  # in the order a run submits
    assert plan.values == ("square/0",)
    cells, record, square = plan.kinds
    assert (cells.kind, cells.missing, cells.finished, cells.median_s) == ("cell/s#/ta#", 2, 4, 150.0)
    assert record.median_s is None
    assert (square.kind, square.cached, square.median_s) == ("square/#", True, None)  # none made yet
    text = "\n".join(plan.lines())
    assert "4 of 7 records finished; 3 to make" in text
    assert "median 150 core-s, so about 0.1 core-h" in text
    assert "record/#: 1 missing; no finished record of this kind" in text
    assert "cached square/#: 1 missing; no finished cached value of this kind" in text
    assert "1 record of unknown cost, 1 cached value of unknown cost" in text
    # the engine logs what each cached value took where it ran; a folder reusing that one estimates from it
    other = tmp_path / "other"
    other.mkdir()
    other_settings = [Job(j.key, j.fn, j.args, j.needs, j.outputs, "v9" if j.is_record else "") for j in _graph(other)]
    run_jobs(other_settings, runner=make_runner(CampaignConfig(workers=0)), ledger=_ledger(other))
    logged = read_records(other / "ledger.costs.jsonl")
    assert [r["key"] for r in logged] == ["square/0", "square/1", "square/2"]
    assert all(r["core_s"] >= 0 and r["wall_s"] >= 0 and r["machine"] for r in logged)
    assert not (other / "ledger.jsonl").read_text().count("square/")  # not records
    reusing = plan_jobs(_costed_graph(tmp_path), _ledger(tmp_path, reuse_from=(other / "ledger.jsonl",)))
    estimated = reusing.kinds[-1]
    assert (estimated.kind, estimated.finished) == ("square/#", 3)
    assert estimated.median_s == sorted(r["core_s"] for r in logged)[1]
    assert read_records(tmp_path / "ledger.jsonl") == before and not (tmp_path / "sq0.pkl").exists()  # ran nothing
    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    (checkpoints / "square_0_abc.opi").write_bytes(b"")  # a partition stopped with its session
    (checkpoints / "cell_s0_ta10_abc.pt").write_bytes(b"")  # a finished job's leftover: not listed
    resuming = plan_jobs(_costed_graph(tmp_path), _ledger(tmp_path), checkpoints=checkpoints)
    assert resuming.resuming == ("square/0",) and "  resuming from checkpoints: square/0" in resuming.lines()
    narrowed = plan_jobs(_costed_graph(tmp_path), _ledger(tmp_path), only=("record/*",))
    assert narrowed.missing == ("record/0",) and narrowed.values == ("square/0",)
    with pytest.raises(CampaignError, match="'trial/\\*' matches no record job"):
        plan_jobs(_costed_graph(tmp_path), _ledger(tmp_path), only=("trial/*",))


def test_opi_checkpoints_are_committed_with_the_records_and_the_other_checkpoints_stay_local():
    """A partition longer than a session resumes on a fresh clone only if its ``.opi`` file is in
    git; a trial's DQN checkpoint, g's per-minute progress and the fit cache are too big to be."""
    from experiments.campaign import checkpoint_path
    from experiments.campaign.engine import fit_cache_beside

    repo = Path(__file__).resolve().parents[1]
    out = Path("benchmarks/results/some_campaign")
    opi = checkpoint_path(out, "partition/stack3/t4", "0af1e24bb62a", ".opi")
    local = [checkpoint_path(out, "trial/dqn/stack3/t0", "fp", ".pt"), Path(f"{opi}.fit-71936e921c8b9bc3"),
             fit_cache_beside(opi) / "0123abcd.fit"]

    def ignored(path: Path) -> bool:
        done = subprocess.run(["git", "check-ignore", "--no-index", "-q", str(path)], cwd=repo)
        assert done.returncode in (0, 1), f"git check-ignore failed on {path} in {repo}"
        return done.returncode == 0

    assert not ignored(opi)
    assert all(ignored(path) for path in local), [str(p) for p in local if not ignored(p)]


def test_run_growing_lists_the_jobs_again_after_each_record_and_stops_when_none_come(tmp_path):
    """Each record may add jobs (x + 1 once x's record holds an even square); the run goes on
    while the list grows, and a second call finds nothing to do."""
    from experiments.campaign import run_growing

    ledger = _ledger(tmp_path)

    def make_jobs():
        done = ledger.finished({f"plain/{x}": "v1" for x in range(10)})
        xs = [0] + [int(k.split("/")[1]) + 1 for k, r in done.items() if r["x"] % 2 == 0]
        return [Job(f"plain/{x}", _plain, (x,), fingerprint="v1") for x in sorted(set(xs))]

    runners = []
    run = run_growing(make_jobs, make_runner=lambda: runners.append(1) or make_runner(CampaignConfig(workers=0)),
                      ledger=ledger)
    assert run.new_keys == ["plain/0", "plain/1"] and len(runners) == 1  # 1 is odd: nothing more
    assert sorted(run.records) == ["plain/0", "plain/1"]
    again = run_growing(make_jobs, make_runner=lambda: make_runner(CampaignConfig(workers=0)), ledger=ledger)
    assert again.new_keys == [] and sorted(again.records) == ["plain/0", "plain/1"]


def test_a_job_a_record_adds_runs_in_its_place_before_the_jobs_listed_after_it(tmp_path):
    """Figure 4.5's reported cells of one task, added once its selection finishes, go before the
    lower-priority cells listed already (not at the end of the pass)."""
    from experiments.campaign import run_growing

    ledger = _ledger(tmp_path)

    def make_jobs():
        chosen = "select/0" in ledger.finished({"select/0": "v1"})
        return [Job("select/0", _plain, (0,), fingerprint="v1"),
                *([Job("report/0", _plain, (1,), fingerprint="v1")] if chosen else []),
                *(Job(f"later/{x}", _plain, (x,), fingerprint="v1") for x in range(2))]

    run = run_growing(make_jobs, make_runner=lambda: make_runner(CampaignConfig(workers=0)), ledger=ledger)
    assert run.new_keys == ["select/0", "report/0", "later/0", "later/1"]
    assert list(run.records) == ["select/0", "report/0", "later/0", "later/1"]


def test_an_estimate_draws_on_records_of_machines_like_this_one_where_there_are_any() -> None:
    """A fit costs several times more core-seconds on a CPU without bf16 units: where some finished
    records of a kind were made on this machine's kind, the estimate is their median, and says so."""
    from experiments.campaign.plan import _estimates, machine_kind

    assert machine_kind({"cpu_auto_precision": "fp32", "gpu": None}) == "fp32 CPU"
    assert machine_kind({"cpu_auto_precision": "bf16", "gpu": "NVIDIA H100"}) == "NVIDIA H100"
    assert machine_kind(None) is None and machine_kind({"cpu": "x"}) is None
    bf16, fp32 = {"cpu_auto_precision": "bf16", "gpu": None}, {"cpu_auto_precision": "fp32", "gpu": None}
    finished = [{"key": "partition/a/t0", "core_s": 100.0, "machine": bf16},
                {"key": "partition/a/t1", "core_s": 120.0, "machine": bf16},
                {"key": "partition/a/t2", "core_s": 400.0, "machine": fp32},
                {"key": "partition/a/t3", "core_s": 600.0, "machine": fp32},
                {"key": "partition/a/t4", "core_s": 80.0}]
    keys = ("partition/a/t5", "partition/a/t6")
    (here,) = _estimates(keys, finished, here="fp32 CPU")
    assert (here.finished, here.median_s, here.machine) == (2, 500.0, "fp32 CPU")
    assert "the 2 finished on fp32 CPU machines like this one took a median 500 core-s" in here.line()
    (anywhere,) = _estimates(keys, finished, here="NVIDIA H100")  # none made on such a machine: all count
    assert (anywhere.finished, anywhere.median_s, anywhere.machine) == (5, 120.0, None)
    assert "the 5 finished took a median 120 core-s" in anywhere.line()
