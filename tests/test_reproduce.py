"""scripts.reproduce: one command per thesis experiment, its defaults overridable."""

from __future__ import annotations

import json

import pytest

from scripts import reproduce


def test_unknown_experiment_names_the_value(capsys):
    with pytest.raises(SystemExit) as exc:
        reproduce.main(["figure-9-9"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "figure-9-9" in err and "figure-4-5" in err and "table-4-1" in err


def test_a_given_flag_wins_over_the_experiment_default(tmp_path):
    stats = reproduce.main(["figure-4-5", "--tiny", "--no-progress", "--out", str(tmp_path / "g"),
                            "--publish-dir", str(tmp_path / "pub")])
    assert stats.new == 2
    doc = json.loads((tmp_path / "pub" / "figure_4_5.json").read_text())  # the default --publish name
    assert doc["experiment"].startswith("thesis Figure 4.5")
    assert (tmp_path / "g" / "grid_search.json").exists() and not (tmp_path / "runs").exists()


def _table_request(argv):
    from experiments.report.table_4_1 import EXPERIMENT
    from scripts._cli import campaign_cli

    return campaign_cli(EXPERIMENT.config, argv, prog="scripts.transfer_table", description="",
                        out_default="runs/t", presets=dict(EXPERIMENT.presets),
                        output_name=EXPERIMENT.output_name, legacy_flags=dict(EXPERIMENT.legacy_flags))


def test_figure_4_2_is_a_preset_of_the_table_config_and_flags_override_it():
    from experiments.table_4_1 import TableConfig

    req = _table_request(["--preset", "figure-4-2", "--seeds", "3", "--rows", "stack2-stack3"])
    assert req.config == TableConfig.figure_4_2(seeds=3, rows=("stack2-stack3",))
    assert req.stems[0].name == "figure_4_2"


def test_the_settled_g_presets_are_the_flags_their_campaigns_ran_with():
    """``--preset settled-g`` / ``context`` stand for the flags the committed campaigns were run
    with: the same config, so the same fingerprints and the same ledgers."""
    from experiments.figure_4_5 import SweepConfig
    from experiments.report.figure_4_5 import EXPERIMENT as FIGURE
    from experiments.table_4_1 import TableConfig
    from scripts._cli import campaign_cli

    settled = dict(classifier="drn_context", augment="d4", train_steps=1500, warm_steps=500)
    grid = dict(selection_seed=100, size_thresholds=(100, 200), confidence_thresholds=(0.5, 0.9))
    req = _table_request(["--preset", "settled-g"])
    bold = ("stack2-stack3", "stack2-stairs3", "stack3-stairs3", "component3-stack3")
    rest = ("stack3-two_stacks4", "stack2-component3", "stairs3-stack3", "stairs3-two_stacks4", "stairs3-component3",
            "component3-stairs3")
    assert req.config == TableConfig(**settled, scripted_epsilon=0.2, methods=("options", "dqn"), rows=bold + rest)
    for preset, epsilon in (("settled-g", 0.2), ("context", 0.0)):
        config = campaign_cli(SweepConfig, ["--preset", preset, "--seeds", "2"], prog="x", description="",
                              out_default="runs/x", presets=dict(FIGURE.presets), output_name=FIGURE.output_name).config
        assert config == SweepConfig(**settled, **grid, scripted_epsilon=epsilon, seeds=2)


def test_earlier_flags_and_comma_lists_still_parse():
    from experiments.table_4_1 import TableConfig

    req = _table_request(["--trials", "2", "--source-steps=3000", "--source-transitions", "3000",
                          "--rows", "stack2-stack3,stack2-stairs3", "--methods", "dqn", "options"])
    assert req.config == TableConfig(seeds=2, collect_steps=3000, num_transitions=3000,
                                     rows=("stack2-stack3", "stack2-stairs3"), methods=("dqn", "options"))


def test_campaign_help_is_generated_from_the_config(capsys):
    with pytest.raises(SystemExit) as exc:
        _table_request(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    # a field's docstring is its help, and its default is the preset's
    assert "Env-step budget per method on the target task" in out and "30000" in out and "--trials" in out


# ------------------------------------------------------------------ a toy driver, registered from the test
def _toy_square(x):
    return {"square": x * x}


def _toy_jobs(config, out):
    from experiments.campaign import Job

    return [Job(f"toy/{x}", _toy_square, (x,), fingerprint=str(config.power)) for x in range(config.count)]


def _toy_run(config, out, on_record):
    from types import SimpleNamespace

    from experiments.campaign import Ledger, make_runner, run_jobs

    jobs = _toy_jobs(config, out)
    run = run_jobs(jobs, runner=make_runner(config), ledger=Ledger(out / "toy.jsonl", experiment="toy", protocol=1),
                   on_record=on_record)
    return SimpleNamespace(new=len(run.new_keys), skipped=len(jobs) - len(run.new_keys), wall_s=run.wall_s,
                           records=list(run.records.values()))


def _toy_report(config, stats, command, out):
    total = sum(r["square"] for r in stats.records)
    return {"sum_of_squares": total, "command": command}, lambda path: path.write_bytes(b"png"), [f"sum {total}"]


def test_a_new_driver_is_one_experiment_and_one_registry_line(tmp_path, capsys):
    from dataclasses import dataclass

    from experiments.campaign import CampaignConfig
    from experiments.campaign.experiment import Experiment
    from experiments.registry import register_experiment, unregister_experiment
    from scripts import campaign

    @dataclass(frozen=True)
    class ToyConfig(CampaignConfig):
        """A toy campaign."""

        count: int = 3
        """Numbers to square."""
        power: int = 2
        """The power (part of every record's fingerprint)."""

    toy = Experiment(name="toy", config=ToyConfig, presets={"reported": lambda: ToyConfig(workers=0)},
                     run=_toy_run, total=lambda c: c.count, finished=lambda c, out: 0, report=_toy_report,
                     output_name=lambda c: "toy")
    register_experiment(toy)
    try:
        stats = campaign.main(["toy", "--count", "4", "--out", str(tmp_path), "--no-progress"])
        assert stats.new == 4
        doc = json.loads((tmp_path / "toy.json").read_text())
        assert doc["sum_of_squares"] == 0 + 1 + 4 + 9 and (tmp_path / "toy.png").read_bytes() == b"png"
        assert "sum 14" in capsys.readouterr().out
        assert campaign.main(["toy", "--count", "4", "--out", str(tmp_path), "--no-progress"]).new == 0  # resumed
        with pytest.raises(SystemExit):  # other settings refuse the ledger
            campaign.main(["toy", "--power", "3", "--out", str(tmp_path), "--no-progress"])
    finally:
        unregister_experiment("toy")
    with pytest.raises(SystemExit):
        campaign.main(["toy"])
    assert "unknown experiment 'toy'" in capsys.readouterr().err


def test_a_tiny_run_never_publishes_over_the_reported_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stats = reproduce.main(["figure-4-5", "--tiny", "--no-progress", "--out", str(tmp_path / "g")])
    assert stats.new == 2 and (tmp_path / "g" / "grid_search.json").exists()
    assert not (tmp_path / "benchmarks").exists()


def test_a_run_with_its_own_out_publishes_only_when_told(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = ["table-4-1", "--report-only", "--no-progress", "--out", str(tmp_path / "t")]
    reproduce.main(run)
    assert (tmp_path / "t" / "table_4_1.json").exists()
    assert not (tmp_path / "benchmarks").exists()  # the reported results are left alone
    reproduce.main([*run, "--publish", "table_4_1"])
    assert (tmp_path / "benchmarks" / "results" / "table_4_1.json").exists()


def test_plan_prints_what_is_left_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "g"
    plan = reproduce.main(["figure-4-5", "--tiny", "--no-progress", "--out", str(out), "--plan"])
    printed = capsys.readouterr().out
    assert f"plan: 0 of {plan.total} records finished; {plan.total} to make" in printed
    assert plan.values and "next: " in printed
    assert not out.exists() or not any(out.rglob("*.jsonl"))  # no ledger, no dataset: nothing ran
