"""scripts.grid_search: tiny end-to-end run, resume, determinism, bad input."""

from __future__ import annotations

import json
import os
import pickle
import socket
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.campaign import CampaignError, jsonable, read_records
from experiments.figure_4_5 import LEDGER_FILE, SweepConfig
from scripts import grid_search


def _cells(path):
    return [r for r in read_records(path) if r["kind"] == "cell"]


def _run(out, *extra):
    return grid_search.main(["--tiny", "--no-progress", "--out", str(out), *extra])


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("grid")
    first = _run(out)
    return out, first


def test_tiny_end_to_end_writes_json_png_and_cells(tiny_run):
    out, stats = tiny_run
    assert stats.total_cells == 2 and stats.new == 2 and stats.collections == 1
    doc = json.loads((out / "grid_search.json").read_text())
    cells = doc["tasks"]["stack"]["cells"]
    assert [(c["size_threshold"], c["confidence_threshold"]) for c in cells] == [(0, 0.0), (5, 0.0)]
    for c in cells:
        assert c["n"] == 1 and len(c["rewards"]) == 1
        assert 0.0 <= c["mean_reward"] <= 10.0 and c["std_reward"] is None  # one seed: no spread
    assert doc["config"]["tasks"] == ["stack"] and doc["run"]["wall_s"] > 0
    assert (out / "grid_search.png").stat().st_size > 1000
    assert len(_cells(out / LEDGER_FILE)) == 2
    scale = doc["scale"]
    assert (scale["resolution"], scale["workspace_m"], scale["transitions"], scale["seeds"]) == (32, 0.448, 80, 1)
    refs = doc["tasks"]["stack"]["references"]
    assert refs["scripted"]["rewards"] == [10.0]  # the solver's ceiling on the 2-puck stack
    assert 0.0 <= refs["random"]["rewards"][0] < 10.0 and refs["random"]["seeds"] == [0]
    assert doc["tasks"]["stack"]["collection"]["seeds"] == [0]
    assert doc["tasks"]["stack"]["best_cell"]["1"]["n"] == 1
    # what each cell cost in CPU time: the cell, OPI's last fit of g, the shared reward fit, the dataset
    for c in cells:
        assert c["cell_core_s"][0] > 0 and c["iterations"][0] >= 1
        assert c["g_last_fit_core_s"][0] > 0
    (fit,) = (out / "datasets").glob("*_g0.pkl")
    with open(fit, "rb") as f:  # the shared reward fit's own cost, read from the fit itself
        reward_fit_core_s = pickle.load(f).train_report.core_seconds
    collection = doc["tasks"]["stack"]["collection"]
    assert collection["core_s"][0] > 0 and reward_fit_core_s > 0
    assert collection["reward_fit_core_s"] == [reward_fit_core_s]
    # the reward fit saved its progress beside its checkpoint while it ran and cleaned up after
    assert not list((out / "checkpoints").glob("reward_fit_*.fit*"))


def test_resume_does_no_new_work_and_publishes(tiny_run, tmp_path):
    out, first = tiny_run
    fits = sorted((out / "datasets").glob("*_g0.pkl"))
    assert len(fits) == 1  # g's reward fit, shared by both cells
    again = _run(out, "--publish", "fig", "--publish-dir", str(tmp_path))
    assert again.new == 0 and again.skipped == 2 and again.collections == 0
    assert json.loads((tmp_path / "fig.json").read_text())["tasks"]["stack"]["cells"][0]["n"] == 1
    assert (tmp_path / "fig.png").stat().st_size > 1000
    # the per-seed tables, from the JSON alone: one row per cell and seed, its reward and partition
    table = (tmp_path / "fig.md").read_text()
    doc = json.loads((tmp_path / "fig.json").read_text())
    rows = [line for line in table.splitlines() if line.startswith("| ") and "| 0 |" in line]
    assert len(rows) == 2
    for row, cell in zip(rows, doc["tasks"]["stack"]["cells"]):
        assert f"T_a {cell['size_threshold']}, T_c 0" in row and f"| {cell['rewards'][0]:.1f} |" in row
        assert f"| {cell['num_sa_blocks'][0]} / {cell['num_state_blocks'][0]} | {cell['stop_reasons'][0]} |" in row
    assert doc["command"] in table
    assert len(_cells(out / LEDGER_FILE)) == 2
    assert sorted(r["mean_reward"] for r in again.rows) == sorted(r["mean_reward"] for r in first.rows)


def test_resume_finishes_only_missing_cells_and_is_deterministic(tiny_run, tmp_path):
    out, first = tiny_run
    lines = [line for line in (out / LEDGER_FILE).read_text().splitlines() if '"kind": "cell"' in line]
    (tmp_path / LEDGER_FILE).write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])  # torn append
    partial = _run(tmp_path, "--workers", "1")  # the process pool path
    assert partial.new == 1 and partial.skipped == 1
    key = lambda r: (r["size_threshold"], r["confidence_threshold"])  # noqa: E731
    same = {key(r): r["mean_reward"] for r in first.rows}
    assert {key(r): r["mean_reward"] for r in partial.rows} == same
    assert len(_cells(tmp_path / LEDGER_FILE)) == 2  # the append closed the torn line first


def test_other_settings_refuse_the_results_file(tiny_run):
    out, _ = tiny_run
    with pytest.raises(SystemExit):
        _run(out, "--episodes", "3")


@pytest.mark.parametrize("argv, needle", [
    (["--tasks", "stack,nosuchtask"], "nosuchtask"),
    (["--size-thresholds", "5,-1"], "-1"),
    (["--confidence-thresholds", "0,1.5"], "1.5"),
    (["--confidence-thresholds", "-0.1"], "-0.1"),
    (["--confidence-rule", "nope"], "nope"),
    (["--classifier", "nope"], "nope"),
    (["--extra-policies", "deepest/nope"], "deepest/nope"),
    (["--extra-policies", "widest"], "widest"),
])
def test_bad_input_names_the_value(tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        grid_search.main(["--tiny", "--no-progress", "--out", str(tmp_path), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and needle in err
    assert not (tmp_path / LEDGER_FILE).exists()


def test_ray_address_without_ray_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    with pytest.raises(SystemExit):
        grid_search.main(["--tiny", "--no-progress", "--out", str(tmp_path), "--ray-address", "auto"])
    err = capsys.readouterr().err
    assert "needs ray" in err and "sweeps" in err


def test_unreachable_ray_cluster_is_a_one_line_error(tmp_path, capsys):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(SystemExit) as exc:
        grid_search.main(["--tiny", "--no-progress", "--out", str(tmp_path), "--ray-address", f"127.0.0.1:{port}"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ClusterError") and f"127.0.0.1:{port}" in err


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A single-node Ray cluster on this machine, started as a user would:
    ``ray get-auth-token --generate`` then ``ray start --head`` (HOME points at a temporary
    folder, so the token and the session files stay out of the user's home)."""
    pytest.importorskip("ray", reason="ray is a dev dependency; install the project with [dev]")
    home = tmp_path_factory.mktemp("ray_home")
    env = {**os.environ, "HOME": str(home), "RAY_USAGE_STATS_ENABLED": "0"}
    ray_cli = [sys.executable, "-m", "ray.scripts.scripts"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    subprocess.run([*ray_cli, "get-auth-token", "--generate"], env=env, check=True, capture_output=True)
    subprocess.run([*ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
                    "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"],
                   env=env, check=True, capture_output=True, timeout=120)
    old_home = os.environ.get("HOME")
    os.environ["HOME"] = str(home)  # the driver reads the same token
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        if old_home is not None:
            os.environ["HOME"] = old_home
        subprocess.run([*ray_cli, "stop", "--force"], env=env, capture_output=True, timeout=120)


def test_sweep_runs_on_a_local_ray_cluster(ray_cluster, tiny_run, tmp_path):
    out = tmp_path / "ray"
    stats = _run(out, "--ray-address", ray_cluster)
    assert stats.total_cells == 2 and stats.new == 2
    local_out, _ = tiny_run
    on_ray = sorted((r["size_threshold"], r["mean_reward"]) for r in _cells(out / LEDGER_FILE))
    local = sorted((r["size_threshold"], r["mean_reward"]) for r in _cells(local_out / LEDGER_FILE))
    assert on_ray == local  # the same cells, the same values, wherever they ran


def test_config_validation_direct():
    with pytest.raises(CampaignError, match="T_a"):
        SweepConfig(size_thresholds=(-3,))
    assert SweepConfig.tiny().cells()[0].env_id == "pucks/Stack-v0"
    assert len(SweepConfig().cells()) == 3 * 5 * 2 * 2
    with pytest.raises(CampaignError, match="num_transitions=200"):
        SweepConfig(collect_steps=100, num_transitions=200)
    with pytest.raises(CampaignError, match="train_steps"):
        SweepConfig(train_steps=2)


def test_robust_projection_is_a_column_of_its_own(tiny_run, tmp_path):
    """A robust column reuses the datasets and g's reward fit of the thesis column: no collection."""
    out, _ = tiny_run
    import shutil

    shutil.copytree(out, tmp_path / "g")
    stats = _run(tmp_path / "g", "--min-block-areas", "1,4")
    assert stats.collections == 0 and stats.skipped == 2 and stats.new == 2
    doc = json.loads((tmp_path / "g" / "grid_search.json").read_text())
    cells = doc["tasks"]["stack"]["cells"]
    assert [c["min_block_area"] for c in cells] == [1, 1, 4, 4]
    assert set(doc["tasks"]["stack"]["best_cell"]) == {"1", "4"}


def test_a_selection_seed_chooses_the_cell_and_is_kept_out_of_the_reported_means():
    """The cell is chosen on the selection seed alone; means, stds and references are over the others."""
    from experiments.report.figure_4_5 import summarise

    config = SweepConfig.tiny(seeds=2, selection_seed=100)
    assert config.all_seeds() == [100, 0, 1] and {c.seed for c in config.cells()} == {100, 0, 1}
    # T_a = 0 wins on the reported seeds, T_a = 5 on the selection seed: the selection seed decides
    reward = {(100, 0): 2.0, (100, 5): 9.0, (0, 0): 8.0, (0, 5): 4.0, (1, 0): 6.0, (1, 5): 2.0}
    rows = [{"kind": "cell", "env_id": "pucks/Stack-v0", "seed": s, "size_threshold": ta, "confidence_threshold": 0.0,
             "min_block_area": 1, "mean_reward": r, "success_rate": r / 10, "num_sa_blocks": 3,
             "stop_reason": "converged", "num_state_blocks": 3, "wall_s": 1.0} for (s, ta), r in reward.items()]
    refs = [{"env_id": "pucks/Stack-v0", "seed": s, "random": {"mean_reward": float(s)},
             "scripted": {"mean_reward": 10.0}} for s in (100, 0, 1)]
    summary = summarise(config, rows, refs)
    task = summary["tasks"]["stack"]
    by_ta = {c["size_threshold"]: c for c in task["cells"]}
    assert by_ta[0]["seeds"] == [0, 1] and by_ta[0]["mean_reward"] == 7.0 and by_ta[0]["selection_reward"] == 2.0
    # the sample std (ddof 1) of 8 and 6, as the report declares
    assert by_ta[0]["std_reward"] == pytest.approx(2 ** 0.5) and "ddof 1" in summary["spread"]
    assert task["best_cell"]["1"]["size_threshold"] == 0  # by the reported seeds themselves
    chosen = task["chosen_cell"]["1"]
    assert chosen["size_threshold"] == 5 and chosen["mean_reward"] == 3.0 and chosen["selection_reward"] == 9.0
    assert (chosen["selection_cells_scored"], chosen["selection_cells"]) == (2, 2)
    assert task["references"]["random"]["seeds"] == [0, 1] and task["references"]["random"]["mean_reward"] == 0.5
    # before the selection seed has scored the winning cell, the report names the one leading and says so
    early = summarise(config, [r for r in rows if (r["seed"], r["size_threshold"]) != (100, 5)], refs)
    leading = early["tasks"]["stack"]["chosen_cell"]["1"]
    assert leading["size_threshold"] == 0
    assert (leading["selection_cells_scored"], leading["selection_cells"]) == (1, 2)
    with pytest.raises(CampaignError, match="selection_seed 1 is also a reported seed"):
        SweepConfig.tiny(seeds=2, selection_seed=1)


def test_the_markdown_lists_the_selection_seed_and_the_extra_policies_beside_each_seed():
    """The per-seed tables: the chosen cell first, its selection-seed row, each reported seed's reward,
    extra policy, partition and agreement, and the means over the reported seeds."""
    from experiments.report.figure_4_5 import markdown, summarise

    config = SweepConfig.tiny(seeds=2, selection_seed=100, extra_policies=("proportional/ours",))
    reward = {(100, 0): 2.0, (100, 5): 9.0, (0, 0): 8.0, (0, 5): 4.0, (1, 0): 6.0, (1, 5): 2.0}
    rows = [{"kind": "cell", "env_id": "pucks/Stack-v0", "seed": s, "size_threshold": ta, "confidence_threshold": 0.0,
             "min_block_area": 1, "mean_reward": r, "success_rate": r / 10, "num_sa_blocks": 3 + s,
             "stop_reason": "converged", "num_state_blocks": 4, "wall_s": 1.0, "core_s": 12.0,
             "g_balanced_accuracy": 0.9,
             "extra_policies": {"proportional/ours": {"mean_reward": r / 2, "success_rate": r / 20}},
             **({"agreement": {"pixels": {"refinement_accuracy": 0.5, "share_refinement_accuracy": 0.75}}}
                if s == 1 else {})} for (s, ta), r in reward.items()]
    refs = [{"env_id": "pucks/Stack-v0", "seed": s, "random": {"mean_reward": 0.0}, "scripted": {"mean_reward": 10.0}}
            for s in (100, 0, 1)]
    doc = {"experiment": "thesis Figure 4.5", "config": config.to_dict(), "command": "python -m x",
           **summarise(config, rows, refs)}
    table = markdown(doc)
    lines = [line for line in table.splitlines() if line.startswith("| ")]
    assert "| reward | proportional/ours | blocks / states |" in lines[0]
    # T_a 5 is chosen (9.0 on seed 100) and comes first, its selection row before the reported seeds
    assert lines[1].startswith("| **T_a 5, T_c 0** (chosen) | 100 (selection) | 9.0 | 4.5 |")
    assert lines[2].startswith("|  | 0 | 4.0 | 2.0 | 3 / 4 | converged | 0.900 | - | 12 |")
    assert lines[3].startswith("|  | 1 | 2.0 | 1.0 | 4 / 4 | converged | 0.900 | 0.50 / 0.75 | 12 |")
    assert lines[4].startswith("|  | mean of 2 | 3.00 +- 1.41 | 1.50 +- 0.71 |")
    assert lines[5].startswith("| T_a 0, T_c 0 | 100 (selection) | 2.0 | 1.0 |")
    assert table.endswith("|\n") and "random policy 0.00, scripted 10.00" in table


def test_augmentation_reaches_g_and_only_a_run_that_sets_it_gets_new_fingerprints():
    with pytest.raises(CampaignError, match="'d8'"):
        SweepConfig(augment="d8")
    plain, augmented = SweepConfig(), SweepConfig(augment="d4")
    assert plain.train_config().augment == "none" and augmented.train_config().augment == "d4"
    assert plain.reward_fit_fingerprint("stack") != augmented.reward_fit_fingerprint("stack")
    # the field is left out at its default, so records made before it existed keep their fingerprint
    assert "augment" not in jsonable(plain) and jsonable(augmented)["augment"] == "d4"
    assert plain.dataset_fingerprint("stack") == augmented.dataset_fingerprint("stack")  # g only


def test_lr_drops_reach_g_and_only_a_run_that_sets_them_gets_new_fingerprints():
    with pytest.raises(CampaignError, match="train_lr_drops: .*\\(0.9, 0.5\\)"):
        SweepConfig(train_lr_drops=(0.9, 0.5))
    plain, longer = SweepConfig(train_steps=1500), SweepConfig(train_steps=1500, train_lr_drops=(0.667, 0.833))
    assert plain.train_config().lr_milestones == (500, 1000)
    assert longer.train_config().lr_milestones == (1000, 1250)
    assert SweepConfig(train_steps=1500, selection="original",
                       train_lr_drops=(0.667, 0.833)).train_config().lr_milestones == (1000, 1250)
    assert plain.reward_fit_fingerprint("stack") != longer.reward_fit_fingerprint("stack")
    assert plain.dataset_fingerprint("stack") == longer.dataset_fingerprint("stack")  # g only
    assert "train_lr_drops" not in jsonable(plain) and longer.scale()["drn_lr_drops"] == [0.667, 0.833]
    assert "drn_lr_drops" not in plain.scale()


def test_scripted_epsilon_reaches_the_collection_and_only_a_run_that_sets_it_gets_new_datasets():
    with pytest.raises(CampaignError, match="scripted_epsilon must be in \\[0, 1\\], got -0.1"):
        SweepConfig(scripted_epsilon=-0.1)
    plain, noisy = SweepConfig(), SweepConfig(scripted_epsilon=0.2)
    assert plain.collect_config().scripted_epsilon == 0.0 and noisy.collect_config().scripted_epsilon == 0.2
    assert "scripted_epsilon" not in jsonable(plain) and jsonable(noisy)["scripted_epsilon"] == 0.2
    assert plain.dataset_fingerprint("stairs") != noisy.dataset_fingerprint("stairs")
    assert SweepConfig(scripted_epsilon=0.0).dataset_fingerprint("stairs") == plain.dataset_fingerprint("stairs")
    assert noisy.scale()["scripted_epsilon"] == 0.2


def test_goal_confidence_reads_a_campaigns_reward_fit(tiny_run, tmp_path):
    from benchmarks import goal_confidence

    out, _ = tiny_run
    (dataset,) = (out / "datasets").glob("*.npz")
    (fit,) = (out / "datasets").glob("*_g0.pkl")
    result = goal_confidence.main(["--dataset", str(dataset), "--fit", str(fit), "--states", "5",
                                   "--out", str(tmp_path / "gc.json")])
    assert json.loads((tmp_path / "gc.json").read_text()) == json.loads(json.dumps(result))
    groups = [g for g in result["groups"].values() if g is not None]
    assert groups and result["groups"].keys() == {"goal_reaching", "other_holding"}
    for group in groups:
        assert 1 <= group["states"] <= 5
        assert np.allclose(sum(group["mean_proba_of_recorded_action"]), 1.0)
        shares = [group["share_with_a_pixel_at_least"][str(t)] for t in goal_confidence.THRESHOLDS]
        for low, high in zip(shares, shares[1:]):  # a higher T_c keeps no more states
            assert all(0.0 <= h <= lo <= 1.0 for lo, h in zip(low, high))
    with pytest.raises(ValueError, match="states must be >= 1, got 0"):
        goal_confidence.goal_confidence(None, None, states=0, seed=0)


def test_opi_trace_reruns_a_cell_against_the_world_states(tiny_run, tmp_path):
    """The trace re-collects the committed dataset step for step (else it refuses), re-runs the
    cell's OPI to the ledger's partition, and accounts for every transition."""
    import shutil

    from abstraction.transitions import Transitions
    from benchmarks import opi_trace

    out, _ = tiny_run
    report = opi_trace.main(["--task", "stack", "--seed", "0", "--cell", "5", "0.0", "--per-kind", "3",
                             "--json", str(tmp_path / "trace.json"), "--", "--tiny", "--out", str(out)])
    assert json.loads((tmp_path / "trace.json").read_text())["opi"] == report["opi"]
    (cell,) = [c for c in _cells(out / LEDGER_FILE) if c["size_threshold"] == 5]
    assert (report["opi"]["num_sa_blocks"], report["opi"]["num_state_blocks"]) == (
        cell["num_sa_blocks"], cell["num_state_blocks"])
    n = report["num_transitions"]
    for stage in ("reward_partition", "final_partition"):
        part = report[stage]
        assert sum(b["size"] for b in part["blocks"]) == n
        proj = part["projection"]
        assert sum(s["next_states"] for s in proj["states"]) + proj["unreliable"] == n
        assert sum(k["count"] for k in proj["next_state_kinds"]) == n
        for g in part["goal_pixels"]:  # every pixel g shows as the goal block is resolved by the rules
            assert g["kind"].startswith("full") and g["states"] >= 1
            assert 0 <= g["showing_it_without_a_goal_action"] <= g["states_showing_goal_block"] <= g["states"]
            assert 0 <= g["of_which_reach_the_goal"] <= g["goal_block_pixels"]
            assert sum(c for _, c in g["outcomes"]) <= g["goal_block_pixels"]
    assert any(part["goal_pixels"] for part in (report["reward_partition"], report["final_partition"]))
    assert all(k.startswith(("empty | stacks", "full | stacks")) for k, _ in report["transition_kinds"])

    tampered = tmp_path / "campaign"
    shutil.copytree(out, tampered)
    (path,) = (tampered / "datasets").glob("*.npz")
    data = Transitions.load(path)
    data.states["holding"][3] = 1 - data.states["holding"][3]
    data.save(path)
    with pytest.raises(opi_trace.TraceError, match="transition 3: the re-collection's holding"):
        opi_trace.main(["--task", "stack", "--seed", "0", "--cell", "5", "0.0", "--", "--tiny",
                        "--out", str(tampered)])
    with pytest.raises(opi_trace.TraceError, match="task 'stairs' is not one of"):
        opi_trace.main(["--task", "stairs", "--seed", "0", "--cell", "5", "0.0", "--", "--tiny",
                        "--out", str(out)])



def test_a_cell_stopped_in_opi_resumes_from_its_checkpoint_to_the_same_record(tmp_path, monkeypatch):
    """A cell whose session ended inside OPI continues from OPI's last checkpoint and writes the
    record the uninterrupted campaign wrote; the finished cell leaves no checkpoint behind."""
    from experiments.campaign import resolve
    from experiments.figure_4_5 import cell_job, jobs

    out = tmp_path / "grid"
    steps = ["--collect-steps", "300", "--num-transitions", "300"]  # enough data for OPI to split
    _run(out, *steps, "--size-thresholds", "0")
    [whole] = _cells(out / "cells.jsonl")
    assert whole["iterations"] >= 2, "the cell should refit g after its reward fit"
    config = SweepConfig.tiny(collect_steps=300, num_transitions=300, size_thresholds=(0,))
    graph = {job.key: job for job in jobs(config, out)}
    [cell] = [job for job in graph.values() if job.fn is cell_job]
    inputs = []
    for need in cell.needs:
        key, _, name = need.partition(":")
        outputs = graph[key].outputs
        inputs.append(outputs[name] if name else next(iter(outputs.values())))
    config_arg, key_arg, checkpoint = cell.args

    class SessionEnded(Exception):
        pass

    cls, fit, calls = type(resolve(inputs[1])), type(resolve(inputs[1]))._fit, []

    def first_refit_ends_the_session(self, *a, **k):  # the reward fit, g0, is the dataset's job's
        calls.append(1)
        if len(calls) == 1:
            raise SessionEnded
        return fit(self, *a, **k)

    monkeypatch.setattr(cls, "_fit", first_refit_ends_the_session)
    with pytest.raises(SessionEnded):
        cell_job(config_arg, key_arg, checkpoint, *inputs)
    assert checkpoint.is_file()
    monkeypatch.setattr(cls, "_fit", fit)
    resumed = cell_job(config_arg, key_arg, checkpoint, *inputs)
    assert not checkpoint.exists()
    assert whole["reused_fits"] == 0 and resumed["reused_fits"] >= 1  # the campaign's fit cache at work
    for key, value in resumed.items():
        if not key.endswith(("wall_s", "core_s", "reused_fits")):  # how it was computed differs run to run
            assert whole[key] == jsonable(value), key


def test_extra_policies_play_the_cells_episodes_through_the_same_partition(tmp_path, monkeypatch):
    """An extra policy with the cell's own rules replays the cell's reward exactly; the others are
    recorded beside it, and none changes what the cell is (its fingerprint) or which cell is chosen."""
    from experiments.report.figure_4_5 import EXPERIMENT

    stats = _run(tmp_path, "--extra-policies", "proportional,deepest/original,proportional/original")
    assert stats.new == 2
    for cell in _cells(tmp_path / LEDGER_FILE):
        extras = cell["extra_policies"]
        assert set(extras) == {"proportional", "deepest/original", "proportional/original"}
        assert extras["proportional"]["mean_reward"] == cell["mean_reward"]
        assert 0.0 <= extras["deepest/original"]["mean_reward"] <= 10.0
        assert cell["extra_policies_core_s"] > 0
        assert f"deepest/original {extras['deepest/original']['mean_reward']:.1f}" in EXPERIMENT.describe(cell)
    plain, extra = SweepConfig.tiny(), SweepConfig.tiny(extra_policies=("deepest/original",))
    assert plain.cell_fingerprint("stack") == extra.cell_fingerprint("stack")
    assert "extra_policies" not in jsonable(plain)
    doc = json.loads((tmp_path / "grid_search.json").read_text())
    for cell in doc["tasks"]["stack"]["cells"]:
        assert cell["extra_policies"]["proportional"]["rewards"] == cell["rewards"]
    # a sweep that acts by the original rule scores what the extra policy of that rule scored
    import experiments.pipeline as pipeline

    acting_rules, partition = [], pipeline.partition

    def spy(*args, **kwargs):
        res = partition(*args, **kwargs)
        acting_rules.append(res.agent.policy.acting_confidence_rule)
        return res

    monkeypatch.setattr(pipeline, "partition", spy)
    _run(tmp_path / "ungated", "--acting-confidence-rule", "original")
    assert acting_rules == ["original", "original"]
    ungated = {c["key"]: c["mean_reward"] for c in _cells(tmp_path / "ungated" / LEDGER_FILE)}
    assert ungated == {c["key"]: c["extra_policies"]["proportional/original"]["mean_reward"]
                       for c in _cells(tmp_path / LEDGER_FILE)}


def test_a_cell_scores_its_partition_against_the_exact_one_without_changing_the_cell(tmp_path, tiny_run):
    """``--agreement-states`` adds the final partition's agreement with the task's exact partition
    to each cell's record; the cell's result, fingerprint and settings are those of a plain run."""
    from experiments.report.figure_4_5 import EXPERIMENT

    stats = _run(tmp_path, "--agreement-states", "12")
    assert stats.new == 2
    plain = {c["key"]: c for c in _cells(tiny_run[0] / LEDGER_FILE)}
    for cell in _cells(tmp_path / LEDGER_FILE):
        a = cell["agreement"]
        assert a["states"] == 12 and a["reference"]["blocks"] >= 2 and a["core_s"] > 0
        px = a["pixels"]
        assert 0.0 <= px["homogeneity"] <= 1.0 and 0.0 < px["refinement_accuracy"] <= 1.0
        assert 0.0 < px["share_refinement_accuracy"] <= 1.0
        assert set(px["mapped_back"]) and all(0.0 <= v <= 1.0 for v in px["mapped_back"].values())
        assert cell["mean_reward"] == plain[cell["key"]]["mean_reward"]
        assert cell["num_sa_blocks"] == plain[cell["key"]]["num_sa_blocks"]
        assert f"refinement accuracy {px['refinement_accuracy']:.2f}" in EXPERIMENT.describe(cell)
    doc = json.loads((tmp_path / "grid_search.json").read_text())
    for cell in doc["tasks"]["stack"]["cells"]:
        assert len(cell["refinement_accuracy"]) == len(cell["rewards"]) and None not in cell["refinement_accuracy"]
        assert None not in cell["share_refinement_accuracy"]
    assert SweepConfig.tiny().cell_fingerprint("stack") == SweepConfig.tiny(agreement_states=12).cell_fingerprint("stack")
    assert "agreement_states" not in jsonable(SweepConfig.tiny())
    with pytest.raises(CampaignError, match="agreement_states must be an integer >= 0, got -1"):
        SweepConfig.tiny(agreement_states=-1)


def test_acting_by_another_t_c_rule_is_a_cell_setting_of_its_own():
    plain, ungated = SweepConfig.tiny(), SweepConfig.tiny(acting_confidence_rule="original")
    assert plain.cell_fingerprint("stack") != ungated.cell_fingerprint("stack")
    assert plain.reward_fit_fingerprint("stack") == ungated.reward_fit_fingerprint("stack")  # g is the same
    assert "acting_confidence_rule" not in jsonable(plain) and ungated.scale()["acting_confidence_rule"] == "original"
    with pytest.raises(CampaignError, match="acting_confidence_rule 'loose'"):
        SweepConfig.tiny(acting_confidence_rule="loose")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 500), min_size=1, max_size=5, unique=True),
       st.lists(st.sampled_from([0.0, 0.3, 0.5, 0.7, 0.9, 1.0]), min_size=1, max_size=4, unique=True), st.data())
def test_grid_neighbours_are_the_cell_and_the_next_threshold_on_each_axis(tas, tcs, data):
    config = SweepConfig.tiny(size_thresholds=tuple(tas), confidence_thresholds=tuple(tcs))
    ta, tc = data.draw(st.sampled_from(tas)), data.draw(st.sampled_from(tcs))
    near = config.grid_neighbours(ta, tc)
    rank_a, rank_c = sorted(tas).index(ta), sorted(tcs).index(tc)
    expected = {(ta, tc)} | {(sorted(tas)[r], tc) for r in (rank_a - 1, rank_a + 1) if 0 <= r < len(tas)} \
        | {(ta, sorted(tcs)[r]) for r in (rank_c - 1, rank_c + 1) if 0 <= r < len(tcs)}
    assert set(near) == expected and len(near) == len(expected)
    grid_order = [(a, c) for a in tas for c in tcs]
    assert near == sorted(near, key=grid_order.index)


def test_choose_cell_takes_the_best_and_breaks_ties_by_grid_order():
    from experiments.figure_4_5 import choose_cell

    assert choose_cell([("a", 2.0), ("b", 9.0), ("c", 9.0)]) == "b"
    assert choose_cell([]) is None


def test_reported_cells_chosen_runs_the_chosen_cell_and_its_neighbours_after_the_selection_seed(tmp_path):
    """One command: the selection seed's whole grid first, then on the reported seed only the cell
    it chose and that cell's neighbours (the report chooses the same cell); a rerun does nothing."""
    from experiments.figure_4_5 import cells_to_run

    from experiments.report.figure_4_5 import EXPERIMENT

    args = ("--seeds", "1", "--selection-seed", "100", "--size-thresholds", "0,5,10,20", "--reported-cells", "chosen")
    config = SweepConfig.tiny(seeds=1, selection_seed=100, size_thresholds=(0, 5, 10, 20), reported_cells="chosen")
    before = EXPERIMENT.plan(config, tmp_path).lines()
    assert "  later: stack area 1: the reported seeds' cells wait for the selection seed 100's 4 cells to choose" \
        in before and before[0].startswith("plan: 0 of 6 records finished")  # 4 selection cells, 2 references
    stats = _run(tmp_path, *args)
    assert not any("later:" in line for line in EXPERIMENT.plan(config, tmp_path).lines())
    cells = _cells(tmp_path / LEDGER_FILE)
    selection = {c["size_threshold"]: c["mean_reward"] for c in cells if c["seed"] == 100}
    assert sorted(selection) == [0, 5, 10, 20]
    best = max(selection.values())
    chosen = next(ta for ta in (0, 5, 10, 20) if selection[ta] == best)
    neighbours = {ta for ta in (0, 5, 10, 20) if abs((0, 5, 10, 20).index(ta) - (0, 5, 10, 20).index(chosen)) <= 1}
    assert {c["size_threshold"] for c in cells if c["seed"] == 0} == neighbours
    assert stats.new == 4 + len(neighbours) < 8
    assert config.cell_count() == 4 + 3 == stats.total_cells and SweepConfig.tiny(seeds=1).cell_count() == 2
    doc = json.loads((tmp_path / "grid_search.json").read_text())
    assert doc["tasks"]["stack"]["chosen_cell"]["1"]["size_threshold"] == chosen
    assert _run(tmp_path, *args).new == 0
    assert len(cells_to_run(config, tmp_path / "elsewhere")) == 4  # nothing chosen yet: the selection seed alone
    assert jsonable(config)["reported_cells"] == "chosen" and "reported_cells" not in jsonable(SweepConfig.tiny())
    assert config.cell_fingerprint("stack") == SweepConfig.tiny().cell_fingerprint("stack")
    with pytest.raises(CampaignError, match="needs a selection_seed"):
        SweepConfig.tiny(reported_cells="chosen")
    with pytest.raises(CampaignError, match="reported_cells must be one of grid, chosen, got 'best'"):
        SweepConfig.tiny(selection_seed=100, reported_cells="best")


def test_a_stopped_collection_resumes_from_its_checkpoint_to_the_same_dataset(tmp_path) -> None:
    """A Figure 4.5 dataset cut short leaves a checkpoint; the collect job goes on from it to the
    uninterrupted job's transitions, says it resumed, and removes the file."""
    import dataclasses

    from agents.dqn import checkpoint as dqn_checkpoint
    from experiments.campaign import EARLIER_COST
    from experiments.figure_4_5 import collect_job
    from experiments.pipeline import collect

    config = SweepConfig.tiny()
    task, seed = config.tasks[0], 0
    whole = collect_job(config, task, seed)
    ckpt = tmp_path / "checkpoints" / "dataset.pt"
    collection = config.collect_config()
    env = config.task_spec(task).make()  # the first session: half the steps, then it stops
    collect(env, dataclasses.replace(collection, steps=collection.steps // 2), seed=seed, checkpoint_path=ckpt,
            step_checkpoints=True)
    env.close()
    spent = dqn_checkpoint.read(ckpt)["spent"]  # the first session's cost, as its checkpoint kept it
    resumed = collect_job(config, task, seed, ckpt)
    assert not ckpt.exists() and resumed["summary"]["resumed"] is True
    assert resumed["summary"]["core_s"] > spent["core_s"] > 0 and resumed["summary"]["wall_s"] > spent["wall_s"]
    assert whole["summary"]["core_s"] > 0 and "resumed" not in whole["summary"]
    # the engine's cost log adds what the first session spent (EARLIER_COST); a whole run has none
    assert resumed[EARLIER_COST] == spent and EARLIER_COST not in whole
    a, b = whole["dataset"], resumed["dataset"]
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rewards, b.rewards)
    assert np.array_equal(a.states["heightmap"], b.states["heightmap"])


def test_a_resumed_reward_fit_hands_its_earlier_sessions_cost_to_the_cost_log(tmp_path, monkeypatch) -> None:
    """A reward fit resumed from its progress file reports what its earlier sessions spent; the job
    passes that on (``EARLIER_COST``), so the campaign's cost log counts the whole fit, and a fit
    that ran in one piece, or was reused from the cache of finished fits, passes nothing."""
    import dataclasses

    import abstraction.opi
    from experiments.campaign import EARLIER_COST
    from experiments.figure_4_5 import collect_job, reward_fit_job

    config = SweepConfig.tiny()
    task, seed = config.tasks[0], 0
    data = collect_job(config, task, seed)["dataset"]
    fit_on_rewards = abstraction.opi.fit_on_rewards
    whole = reward_fit_job(config, task, seed, tmp_path / "reward_fit.pkl", data)
    assert EARLIER_COST not in whole and whole["reward_fit"].train_report.earlier_core_seconds == 0.0

    def resumed_fit(transitions, classifier, opi, report_changes):
        fitted = fit_on_rewards(transitions, classifier, opi)
        fitted.train_report = dataclasses.replace(fitted.train_report, **report_changes)
        return fitted

    monkeypatch.setattr(abstraction.opi, "fit_on_rewards",
                        lambda *a: resumed_fit(*a, {"earlier_seconds": 90.0, "earlier_core_seconds": 70.0}))
    resumed = reward_fit_job(config, task, seed, tmp_path / "again.pkl", data)
    assert resumed[EARLIER_COST] == {"wall_s": 90.0, "core_s": 70.0}
    assert set(resumed) == {"reward_fit", EARLIER_COST}
    monkeypatch.setattr(abstraction.opi, "fit_on_rewards", lambda *a: resumed_fit(
        *a, {"earlier_seconds": 90.0, "earlier_core_seconds": 70.0, "reused": True}))
    assert EARLIER_COST not in reward_fit_job(config, task, seed, tmp_path / "cached.pkl", data)
