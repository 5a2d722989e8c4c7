"""scripts.transfer_table (Table 4.1): tiny end-to-end run, caching, resume, determinism, statistics."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from experiments.campaign import CampaignError, jsonable, read_records
from experiments.report.stats import welch_p
from experiments.report.table_4_1 import markdown, success_curve, summarise, text_lines
from experiments.table_4_1 import LEDGER_FILE, ROWS, TABLE_4_1, TableConfig
from scripts import transfer_table


def _run(out, *extra):
    return transfer_table.main(["--tiny", "--no-progress", "--out", str(out), *extra])


@pytest.fixture(scope="module")
def two_rows(tmp_path_factory):
    """Two rows with the same source task, one trial each."""
    out = tmp_path_factory.mktemp("table")
    return out, _run(out, "--rows", "stack2-stack3,stack2-stairs3")


def test_tiny_table_writes_the_schema_and_shares_the_source(two_rows):
    out, stats = two_rows
    assert stats.total_jobs == 6 and stats.new == 6
    doc = json.loads((out / "table_4_1.json").read_text())
    assert [r["key"] for r in doc["rows"]] == ["stack2-stack3", "stack2-stairs3"]
    first = doc["rows"][0]
    assert set(first["trials"]) == {"options", "dqn", "shared_weights"}
    for runs in first["trials"].values():
        assert len(runs) == 1 and (runs[0] is None or runs[0] > 0)
    assert set(first["p_values"]) == {"options_vs_dqn", "options_vs_shared_weights"}
    assert first["thesis"]["dqn"] == {"mean": 5335, "std": 1540} and first["status"] == "complete"
    assert "ddof 1" in doc["spread"]  # the sample std, where Figure 4.5 declares the population one
    assert first["scale"]["resolution"] == 32 and first["scale"]["trials"] == 1
    sources = sorted(p.name for p in (out / "sources").iterdir())
    assert sum(n.endswith(".npz") for n in sources) == 1  # one dataset for the shared source task
    assert sum(n.endswith("_dqn.pt") for n in sources) == 1
    assert sum(n.endswith(".pkl") for n in sources) == 1  # one partition for (source, trial 0)
    assert (out / "table_4_1.png").stat().st_size > 1000
    # the markdown table: the thesis's layout, its values beside ours, every trial's steps
    table = (out / "table_4_1.md").read_text()
    assert "| Task | Options | Baseline | Baseline, share weights |" in table and doc["command"] in table
    [main_row, trials_row] = [line for line in table.splitlines() if line.startswith(f"| {first['label']} |")]
    assert "| **2,558 +- 910** | 5,335 +- 1,540 | 10,174 +- 5,855 | complete |" in main_row
    for runs in first["trials"].values():  # one trial each: no p-value, so no bold
        expected = "never (0 of 1)" if runs[0] is None else f"{runs[0]:,} (1 of 1)"
        assert expected in main_row and ("never" if runs[0] is None else f"{runs[0]:,}") in trials_row
    left = {p.name for p in (out / "checkpoints").iterdir()}
    assert left == {"fits"}, "finished jobs leave no checkpoint behind, only g's fit cache"
    assert list((out / "checkpoints" / "fits").glob("*.fit")), "the partition's fits are kept for reuse"


def test_a_folder_at_other_thresholds_reads_the_main_folders_source_and_records(two_rows, tmp_path):
    """--reuse-from: a column that changes only the source partition's T_a collects nothing and
    trains no source DQN again (it reads the main folder's files), reuses the runs that do not
    depend on the partition, and makes only its partition and its options run."""
    main_out, _ = two_rows
    column = tmp_path / "column"
    stats = _run(column, "--rows", "stack2-stack3", "--size-threshold", "3", "--reuse-from", str(main_out))
    assert stats.new == 1  # the options run; the DQN and shared-weights runs are the main folder's
    assert [p.suffix for p in (column / "sources").iterdir()] == [".pkl"]  # its own partition only
    assert [r["key"] for r in read_records(column / "trials.costs.jsonl")] == ["partition/stack2/t0"]
    [options] = [r for r in read_records(column / LEDGER_FILE)]
    assert options["method"] == "options" and options["source_quotient"]["num_states"] >= 1


def test_a_report_borrows_a_baseline_column_it_does_not_run_from_another_campaign(two_rows, tmp_path, capsys):
    """--baselines-from PRESET FOLDER: the report shows that folder's shared weights beside this
    campaign's own columns, checked against the preset's fingerprints, and runs nothing."""
    main_out, _ = two_rows
    mine = tmp_path / "mine"
    rows = ("--rows", "stack2-stack3,stack2-stairs3", "--methods", "options,dqn", "--report-only")
    stats = _run(mine, *rows, "--baselines-from", "tiny", str(main_out))
    assert stats.new == 0
    doc = json.loads((mine / "table_4_1.json").read_text())
    main = json.loads((main_out / "table_4_1.json").read_text())
    assert doc["baselines_from"] == {"shared_weights": {"preset": "tiny", "folder": str(main_out)}}
    assert [r["trials"]["shared_weights"] for r in doc["rows"]] == [r["trials"]["shared_weights"] for r in main["rows"]]
    assert doc["rows"][0]["trials"]["options"] == [] and doc["config"]["methods"] == ["options", "dqn"]
    assert "options_vs_shared_weights" in doc["rows"][0]["p_values"]
    with pytest.raises(SystemExit):  # the folder's records are not what the reported preset makes
        _run(tmp_path / "other", *rows, "--baselines-from", "reported", str(main_out))
    assert "made with other settings" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _run(tmp_path / "other", *rows, "--baselines-from", "nosuch", str(main_out))
    assert "unknown preset 'nosuch'" in capsys.readouterr().err


def test_partition_jobs_checkpoint_opi_beside_the_trials(tmp_path):
    from experiments.campaign import CHECKPOINT_DIR
    from experiments.table_4_1 import jobs, partition_job

    graph = jobs(TableConfig.tiny(rows=("stack2-stack3",)), tmp_path)
    [job] = [j for j in graph if j.fn is partition_job]
    checkpoint = job.args[-1]
    assert checkpoint.parent == tmp_path / CHECKPOINT_DIR and checkpoint.name.startswith("partition_stack2_t0_")


def test_a_resumed_partition_hands_its_earlier_sessions_cost_to_the_cost_log(monkeypatch):
    """OPI resumed from its checkpoint knows what the sessions before spent on it; the partition
    job passes that on (``EARLIER_COST``), so the campaign's cost log counts the whole partition."""
    import experiments.pipeline as pipeline
    from experiments.campaign import EARLIER_COST
    from experiments.table_4_1 import partition_job, source_job

    config = TableConfig.tiny()
    data = source_job(config, "stack2-stack3", None)["dataset"]
    fresh = partition_job(config, "stack2-stack3", 0, None, data)
    assert set(fresh) == {"partition"}  # uninterrupted: the engine's own timing is the whole cost
    real = pipeline.fit_partition

    def resumed(*args, **kwargs):
        result, agent = real(*args, **kwargs)
        return dataclasses.replace(result, earlier_core_seconds=700.0, earlier_wall_seconds=900.0), agent

    monkeypatch.setattr(pipeline, "fit_partition", resumed)
    again = partition_job(config, "stack2-stack3", 0, None, data)
    assert again[EARLIER_COST] == {"wall_s": 900.0, "core_s": 700.0}
    assert again["partition"]["summary"]["num_blocks"] == fresh["partition"]["summary"]["num_blocks"]


def test_resume_does_nothing_new_and_a_fresh_pool_run_gives_the_same_values(two_rows, tmp_path):
    out, first = two_rows
    again = _run(out, "--rows", "stack2-stack3,stack2-stairs3")
    assert again.new == 0 and again.skipped == 6
    lines = (out / LEDGER_FILE).read_text().splitlines()
    (tmp_path / LEDGER_FILE).write_text("\n".join(lines[:4]) + "\n" + lines[4][:20])  # a torn append
    resumed = _run(tmp_path, "--rows", "stack2-stack3,stack2-stairs3", "--workers", "1")
    assert resumed.new == 2 and resumed.skipped == 4
    key = lambda r: r["key"]
    assert {key(r): r["successes"] for r in resumed.rows} == {key(r): r["successes"] for r in first.rows}
    assert len(read_records(tmp_path / LEDGER_FILE)) == 6


def test_other_settings_refuse_the_results_file(two_rows):
    out, _ = two_rows
    with pytest.raises(SystemExit):
        _run(out, "--rows", "stack2-stack3", "--target-steps", "90")


@pytest.mark.parametrize("argv, needle", [
    (["--rows", "stack2-nosuch"], "stack2-nosuch"),
    (["--methods", "options,magic"], "magic"),
    (["--scripted-fraction", "1.5"], "1.5"),
])
def test_bad_input_names_the_value(tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        transfer_table.main(["--tiny", "--no-progress", "--out", str(tmp_path), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and needle in err
    assert not (tmp_path / LEDGER_FILE).exists()


def test_welch_p_value_and_the_rows():
    from scipy import stats

    a, b = [2500.0, 2600.0, 2400.0], [5000.0, 5600.0, 5300.0, 4900.0]
    assert welch_p(a, b) == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert welch_p(a, b) < 0.01 and welch_p([1.0], b) is None
    with pytest.raises(CampaignError, match="num_transitions=50"):
        TableConfig(collect_steps=40, num_transitions=50)


def _trial(method: str, row: str, target: str, seed: int, steps: int | None) -> dict:
    return {"method": method, "row": None if method == "dqn" else row, "target": target, "seed": seed,
            "steps_to_threshold": steps, "end_steps": [10], "successes": [steps is not None]}


def test_the_report_reads_where_options_come_sooner_against_the_thesis():
    """Sooner: means with each never as the budget, on rows whose two columns are complete; bold
    on the same reading needs p < 0.1; the thesis's orderings come from its values."""
    config = TableConfig(rows=("stack2-stack3", "stack3-two_stacks4"), seeds=3, target_steps=1000)
    records = [_trial("options", "stack2-stack3", "stack3", s, v) for s, v in enumerate([100, 200, 300])]
    records += [_trial("dqn", "", "stack3", s, None) for s in range(3)]
    records += [_trial("dqn_shared_weights", "stack2-stack3", "stack3", s, v) for s, v in enumerate([500, None, 400])]
    records += [_trial("options", "stack3-two_stacks4", "two_stacks4", s, v) for s, v in enumerate([900, None, None])]
    records += [_trial("dqn", "", "two_stacks4", s, v) for s, v in enumerate([800, 900, 700])]
    records += [_trial("dqn_shared_weights", "stack3-two_stacks4", "two_stacks4", s, 600) for s in range(2)]
    doc = summarise(config, records)
    first, second = doc["rows"]
    assert not first["bold"]["options_vs_dqn"]  # no DQN trial reached 80%: no p on the reached trials
    assert first["bold_never_as_budget"]["options_vs_dqn"] and not second["bold_never_as_budget"]["options_vs_dqn"]
    vs_dqn, vs_shared = doc["orderings"]["options_vs_dqn"], doc["orderings"]["options_vs_shared_weights"]
    assert vs_dqn["ours_sooner"] == ["stack2-stack3"] and vs_dqn["ours_not_sooner"] == ["stack3-two_stacks4"]
    assert vs_dqn["ours_bold"] == ["stack2-stack3"] and vs_dqn["pending"] == []
    assert vs_dqn["thesis_sooner"] == ["stack2-stack3", "stack3-two_stacks4"]  # the thesis's DQN: a dash on row 2
    assert vs_dqn["thesis_baseline_reached"] == ["stack2-stack3"] and vs_dqn["thesis_bold"] == ["stack2-stack3"]
    assert vs_shared["ours_sooner"] == ["stack2-stack3"] and vs_shared["pending"] == ["stack3-two_stacks4"]
    assert vs_shared["complete"] == 1 and vs_shared["rows"] == 2
    assert "options vs dqn: options sooner on 1 of 2 complete rows" in "\n".join(text_lines(doc))
    # the markdown: ours bold where the never-as-budget reading is, the thesis's bold and dashes as printed
    table = markdown({"experiment": "thesis Table 4.1", "config": config.to_dict(), "command": "python -m x", **doc})
    row_1, row_2 = [line for line in table.splitlines() if line.startswith("| 2 puck stack to 3 puck stack |")
                    or line.startswith("| 3 puck stack to 2 and 2 puck stack |")][:2]
    assert row_1.startswith("| 2 puck stack to 3 puck stack | **200 +- 100** (3 of 3) | never (0 of 3) | 450 +- 71 (2 of 3) |")
    assert "| **2,558 +- 910** | 5,335 +- 1,540 | 10,174 +- 5,855 | complete |" in row_1
    assert row_2.startswith("| 3 puck stack to 2 and 2 puck stack | 900 (1 of 3) | 800 +- 100 (3 of 3) | 600 +- 0 (2 of 2) |")
    assert "| 2,382 +- 432 | - | 3,512 +- 518 |" in row_2 and "budget of 1,000 steps" in table
    assert "options vs dqn: options sooner on 1 of 2 complete rows" in table


def test_the_ten_rows_are_the_thesis_table():
    """Rows, order, wording and the thirty values of the thesis's Table 4.1 (the seed text)."""
    from pathlib import Path

    seed = (Path(__file__).resolve().parents[2] / "shared" / "seeds" / "000_60ffbf7621e343ac.txt")
    expected = [
        ("2 puck stack to 3 puck stack", (2558, 910), (5335, 1540), (10174, 5855)),
        ("3 puck stack to 2 and 2 puck stack", (2382, 432), None, (3512, 518)),
        ("2 puck stack to stairs from 3 pucks", (2444, 487), (4061, 1382), (4958, 3514)),
        ("3 puck stack to stairs from 3 pucks", (1952, 606), (4061, 1382), (5303, 3609)),
        ("2 puck stack to 3 puck component", (2781, 605), (3394, 999), (6641, 5582)),
        ("stairs from 3 pucks to 3 puck stack", (3947, 873), (5335, 1540), (6563, 4299)),
        ("stairs from 3 pucks to 2 and 2 puck stacks", (5552, 3778), None, (5008, 1998)),
        ("stairs from 3 pucks to 3 puck component", (3996, 2693), (3394, 999), (4856, 3600)),
        ("3 puck component to 3 puck stack", (3729, 742), (5335, 1540), (8540, 4908)),
        ("3 puck component to stairs from 3 pucks", (3310, 627), (4061, 1382), (2918, 328)),
    ]
    got = [(r.label, r.thesis["options"], r.thesis["dqn"], r.thesis["shared_weights"]) for r in TABLE_4_1]
    assert got == expected
    assert [r.key for r in TABLE_4_1 if r.bold] == ["stack2-stack3", "stack2-stairs3", "stack3-stairs3",
                                                   "component3-stack3"]
    if seed.exists():  # the table body as the seed prints it: the same labels in the same order
        text = seed.read_text()
        body = text[text.index("Task\tOptions\tBaseline"):].splitlines()[1:11]
        assert [line.split("\t")[0] for line in body] == [e[0] for e in expected]
        numbers = [[int(n) for n in __import__("re").findall(r"\d+", line.split("\t", 1)[1])] for line in body]
        flat = [[v for col in e[1:] if col is not None for v in col] for e in expected]
        assert numbers == flat


def test_success_curve_reads_the_window_rate_at_each_step():
    curve = success_curve([10, 20, 30, 40], [False, True, True, True], np.array([5, 10, 35, 40]), window=2)
    assert curve.tolist() == [0.0, 0.0, 1.0, 1.0]


def test_figure_4_2_runs_in_the_grid_world_with_the_goal_option(tmp_path):
    stats = transfer_table.main(["--tiny", "--no-progress", "--out", str(tmp_path), "--grid-size", "3",
                                 "--methods", "options,goal_option,dqn", "--source-steps", "300",
                                 "--source-transitions", "300", "--scripted-fraction", "0.5"])
    doc = json.loads((tmp_path / "figure_4_2.json").read_text())
    assert doc["experiment"].startswith("thesis Figure 4.2") and doc["rows"][0]["scale"]["grid_size"] == 3
    goal = [r for r in stats.rows if r["method"] == "goal_option"]
    assert len(goal) == 1
    if "skipped" not in goal[0]:  # the goal option exists: it ran, with one option only
        assert goal[0]["num_options"] == 1 and len(goal[0]["returns"]) == goal[0]["episodes"]
    assert (tmp_path / "figure_4_2.png").stat().st_size > 1000
    # the figure's metric: each run's summed reward over the episodes every run of the row has
    cum = doc["rows"][0]["cumulative_reward"]
    ran = [r for r in stats.rows if r.get("returns")]
    assert cum["episodes"] == min(len(r["returns"]) for r in ran) > 0
    for r in ran:
        col = {"options": "options", "goal_option": "goal_option", "dqn": "dqn"}[r["method"]]
        assert cum["columns"][col]["runs"] == [sum(r["returns"][:cum["episodes"]])]
    assert set(cum["p_values"]) == {"options_vs_goal_option", "options_vs_dqn"}  # one run a side: None
    table = (tmp_path / "figure_4_2.md").read_text()
    assert "## Cumulative reward" in table and "thesis:" not in table  # the thesis prints curves here


def test_a_dqn_from_scratch_is_one_run_per_target_and_needs_no_source():
    from experiments.table_4_1 import TrialKey

    config = TableConfig(rows=("stack2-stack3", "stairs3-stack3", "stack2-stairs3"), seeds=2)
    keys = [t.key for t in config.trials()]
    assert len(keys) == len(set(keys)) == 2 * (3 * 3 - 1)  # the two 3-stack rows share their DQN runs
    assert "trial/dqn/stack3/t0" in keys and "trial/dqn/stairs3/t1" in keys
    dqn, options = TrialKey("stack2-stack3", 0, "dqn"), TrialKey("stack2-stack3", 0, "options")
    changed_g = dataclasses.replace(config, train_steps=600)  # another g: the partitions change
    assert changed_g.trial_fingerprint(dqn) == config.trial_fingerprint(dqn)
    assert changed_g.trial_fingerprint(options) != config.trial_fingerprint(options)


def test_a_two_puck_source_has_the_original_redundant_puck():
    row = TABLE_4_1[0]
    spec = TableConfig().source_spec(row)
    assert (spec.num_pucks, spec.goal_size) == (3, 2)
    assert TableConfig(source_extra_pucks=0).source_spec(row).num_pucks == 2
    env = spec.make()
    assert env.unwrapped.task.size == 2 and env.unwrapped.num_pucks == 3
    env.close()


def test_g_switches_reach_the_partitions_and_their_fingerprints():
    config = TableConfig(selection="original", deduplicate=False, confidence_rule="original")
    train = config.train_config()
    assert (train.selection, train.deduplicate, train.eval_every) == ("original", False, 100)
    assert config.partition_config().opi.confidence_rule == "original"
    assert config.partition_fingerprint(TABLE_4_1[0]) != TableConfig().partition_fingerprint(TABLE_4_1[0])
    with pytest.raises(CampaignError, match="'best'"):
        TableConfig(selection="best")


def test_acting_by_another_t_c_rule_changes_only_the_option_trials():
    from experiments.table_4_1 import TrialKey

    plain, ungated = TableConfig(), TableConfig(acting_confidence_rule="original")
    options, dqn = TrialKey("stack2-stack3", 0, "options"), TrialKey("stack2-stack3", 0, "dqn")
    assert plain.trial_fingerprint(options) != ungated.trial_fingerprint(options)
    assert plain.trial_fingerprint(dqn) == ungated.trial_fingerprint(dqn)
    assert plain.partition_fingerprint(TABLE_4_1[0]) == ungated.partition_fingerprint(TABLE_4_1[0])
    assert "acting_confidence_rule" not in jsonable(plain)
    with pytest.raises(CampaignError, match="acting_confidence_rule 'loose'"):
        TableConfig(acting_confidence_rule="loose")


@pytest.mark.parametrize("method", ["dqn", "dqn_shared_weights"])
def test_a_stopped_dqn_trial_resumes_from_its_checkpoint_to_the_same_record(tmp_path, method) -> None:
    """A DQN-baseline trial cut short (its session ended) leaves a checkpoint; the next run of the
    job continues from it, ends with the uninterrupted run's record and removes the file."""
    from agents.dqn import DQNAgent
    from agents.dqn import checkpoint as dqn_checkpoint
    from agents.transfer import run_method
    from experiments.table_4_1 import TrialKey, method_job
    from sim.seeding import seed_everything

    config = TableConfig.tiny(target_steps=80, target_exploration_steps=30)
    trial = TrialKey("stack2-stack3", 0, method)
    env = config.spec("stack", 3).make()
    weights = DQNAgent.for_env(env, config.transfer_config().dqn, seed=7).weights_state() \
        if method == "dqn_shared_weights" else None
    inputs = () if weights is None else (weights,)
    whole = method_job(config, trial, None, *inputs)
    ckpt = tmp_path / "checkpoints" / "trial.pt"
    seed_everything(trial.seed)  # the first session: 40 of the 80 steps, then it stops
    first = run_method(method, env, dataclasses.replace(config, target_steps=40).transfer_config(), seed=trial.seed,
                       source_weights=weights, checkpoint_path=ckpt)
    env.close()
    assert ckpt.is_file() and first["curve"]["end_steps"][-1] < whole["end_steps"][-1]
    spent = dqn_checkpoint.read(ckpt)["spent"]  # what the first session spent, as its checkpoint kept it
    assert spent["core_s"] > 0 and spent["wall_s"] > 0
    old_format = tmp_path / "checkpoints" / "before_spent_was_kept.pt"
    dqn_checkpoint.save({k: v for k, v in dqn_checkpoint.read(ckpt).items() if k != "spent"}, old_format)
    resumed = method_job(config, trial, ckpt, *inputs)
    assert not ckpt.exists()
    for key in ("end_steps", "successes", "returns", "steps_to_threshold", "final_success_rate", "episodes"):
        assert resumed[key] == whole[key], key
    # the cost: the whole run's, over both sessions
    assert whole["core_s"] > 0 and "resumed" not in whole
    assert resumed["resumed"] is True and resumed["core_s"] > spent["core_s"] and resumed["wall_s"] > spent["wall_s"]
    # from a checkpoint that did not keep it, the earlier part is not known: this session's wall time only
    unknown = method_job(config, trial, old_format, *inputs)
    assert unknown["end_steps"] == whole["end_steps"]
    assert unknown["resumed"] is True and "core_s" not in unknown and 0 < unknown["wall_s"]


def test_the_figure_4_2_preset_runs_the_thesis_episode_budgets():
    config = TableConfig.figure_4_2()
    assert (config.target_episodes, config.collect_episodes) == (1000, 1000)
    assert config.transfer_config().episodes == 1000 and config.collect_config().episodes == 1000
    assert config.transfer_config().dqn.exploration_steps == 5000
    assert config.collect_config().dqn.exploration_steps == 5000 and config.num_transitions == 10_000
    # a step budget alone (the Table 4.1 default) leaves the fingerprints as they were
    assert "episodes" not in jsonable(TableConfig().transfer_config())
    assert "episodes" not in jsonable(TableConfig().collect_config())
    with pytest.raises(CampaignError, match="target_episodes must be >= 1"):
        TableConfig(target_episodes=0)
    with pytest.raises(CampaignError, match="collect_episodes must be >= 1"):
        TableConfig(collect_episodes=0)


def test_the_figure_4_2_preset_gives_panel_b_its_1500_source_episodes_and_10k_replays():
    config = TableConfig.figure_4_2()
    panel_a, panel_b = (config.source_collect_config(ROWS[k]) for k in config.rows)
    assert (panel_a.episodes, panel_b.episodes) == (1000, 1500)
    assert panel_b.steps >= 1500 * 20  # the step bound does not cut the 1500 episodes short
    assert {panel_a.dqn.replay_capacity, panel_b.dqn.replay_capacity, config.transfer_config().dqn.replay_capacity} \
        == {10_000}
    assert config.source_fingerprint(ROWS["stack2-stack3"]) != config.source_fingerprint(ROWS["stack3-two_stacks4"])
    assert config.scale()["source_collect_episodes"] == {"stack3": 1500}
    # unset (every Table 4.1 preset), neither field reaches a fingerprint
    table = TableConfig()
    assert table.source_collect_config(ROWS["stack3-stairs3"]) == table.collect_config()
    assert not {"source_collect_episodes", "replay_capacity"} & set(jsonable(table))
    with pytest.raises(CampaignError, match="source_collect_episodes entries"):
        TableConfig(source_collect_episodes=(("stack4", 1500),))
    with pytest.raises(CampaignError, match="replay_capacity must be None or hold num_transitions=10000"):
        TableConfig(replay_capacity=5_000)


def test_an_option_trial_scores_its_source_partition_against_the_exact_one(two_rows):
    """``agreement_states``: the options trial's record also holds its source partition's
    agreement with the source task's exact partition, on the source's scenes and the target's;
    the run itself and every fingerprint are those of a plain trial."""
    import pickle

    from experiments.table_4_1 import TrialKey, method_job

    out, _ = two_rows
    [source_partition] = (out / "sources").glob("*.pkl")
    trial = TrialKey("stack2-stack3", 0, "options")
    config = TableConfig.tiny(agreement_states=6)
    record = method_job(config, trial, None, pickle.loads(source_partition.read_bytes()))
    [plain] = [r for r in read_records(out / LEDGER_FILE) if r["key"] == trial.key]
    assert record["end_steps"] == plain["end_steps"] and record["successes"] == plain["successes"]
    assert "source_agreement" not in plain
    agreement = record["source_agreement"]
    assert set(agreement["scenes"]) == {"task", "target"} and agreement["states"] == 6
    assert agreement["reference"]["blocks"] >= 2 and agreement["core_s"] > 0
    for scene in agreement["scenes"].values():
        px = scene["pixels"]
        assert 0.0 < px["refinement_accuracy"] <= 1.0 and 0.0 < px["share_refinement_accuracy"] <= 1.0
        assert 0.0 <= px["homogeneity"] <= 1.0 and set(px["mapped_back"])
    assert config.trial_fingerprint(trial) == TableConfig.tiny().trial_fingerprint(trial)
    assert config.partition_fingerprint(ROWS["stack2-stack3"]) == TableConfig.tiny().partition_fingerprint(ROWS["stack2-stack3"])
    assert "agreement_states" not in jsonable(TableConfig.tiny())
    with pytest.raises(CampaignError, match="agreement_states must be an integer >= 0, got -2"):
        TableConfig.tiny(agreement_states=-2)


def test_a_target_with_four_pucks_is_named_not_scored(two_rows):
    """Over four-puck scenes the exact reference is far finer than any learnt partition, so a
    source partition's agreement leaves such a target out, and says so, instead of a near-0 score."""
    import pickle

    from experiments.agreement import MAX_SCORED_PUCKS, partition_agreement

    out, _ = two_rows
    [source_partition] = (out / "sources").glob("*.pkl")
    partition = pickle.loads(source_partition.read_bytes())
    config = TableConfig.tiny()
    source = config.source_spec(ROWS["stack2-stack3"]).make()
    four = config.spec("two_stacks", MAX_SCORED_PUCKS + 1).make()
    agreement = partition_agreement(source, partition["classifier"], partition["quotient"], confidence_threshold=0.0,
                                    other_envs={"target": four}, states=4, reference_states=20)
    assert set(agreement["scenes"]) == {"task"}
    assert agreement["not_scored"]["target"].startswith("4 pucks: over scenes of more than 3")


def test_a_stopped_source_resumes_from_its_checkpoint_to_the_same_values(tmp_path) -> None:
    """A source collection cut short leaves a checkpoint; the source job continues from it to the
    uninterrupted job's dataset and weights, says it resumed, and removes the file."""
    from agents.dqn import checkpoint as dqn_checkpoint
    from experiments.campaign import EARLIER_COST
    from experiments.pipeline import collect
    from experiments.table_4_1 import source_job

    config = TableConfig.tiny()
    row = "stack2-stack3"
    whole = source_job(config, row, None)
    ckpt = tmp_path / "checkpoints" / "source.pt"
    collection = config.source_collect_config(config.row(row))
    env = config.source_spec(config.row(row)).make()  # the first session: half the steps, then it stops
    collect(env, dataclasses.replace(collection, steps=collection.steps // 2), seed=config.seed,
            checkpoint_path=ckpt, step_checkpoints=True)
    env.close()
    assert ckpt.is_file()
    spent = dqn_checkpoint.read(ckpt)["spent"]
    resumed = source_job(config, row, ckpt)
    assert not ckpt.exists() and resumed["summary"]["resumed"] is True and "resumed" not in whole["summary"]
    # the engine's cost log adds what the first session spent (EARLIER_COST); a whole run has none
    assert resumed[EARLIER_COST] == spent and EARLIER_COST not in whole
    a, b = whole["dataset"], resumed["dataset"]
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rewards, b.rewards)
    assert np.array_equal(a.states["heightmap"], b.states["heightmap"])
    for name, tensor in whole["weights"]["online"].items():
        assert np.array_equal(tensor.numpy(), resumed["weights"]["online"][name].numpy()), name
