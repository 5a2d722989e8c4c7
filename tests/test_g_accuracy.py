"""benchmarks.g_accuracy on a tiny setting: the reference labels follow the world rules, an oracle
g scores 1, a trained g's numbers are in range."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks.g_accuracy import (
    GBenchConfig,
    OracleClassifier,
    Variant,
    evaluate_policy,
    parse_args,
    prepare,
    run_benchmark,
    voted,
    _jsonable,
)
from abstraction.classifiers.registry import make_classifier
from abstraction.classifiers.training import TrainConfig
from envs.task_table import TaskSpec
from experiments.exact_reference import Descriptors, descriptor, generate_states
from sim import rules
from sim.seeding import make_rng
from sim.state import WorldState

RES = 32


def _env(task: str = "stairs"):
    return TaskSpec(task, num_pucks=3, resolution=RES).make()


def test_outcome_maps_follow_the_world_rules_pixel_by_pixel() -> None:
    env = _env()
    u = env.unwrapped
    desc = Descriptors(u.task.is_goal, u.workspace, u._action_xy)
    states = generate_states(env, 12, make_rng(0), desc)
    assert {s.holding for s in states} == {0, 1}
    for rec in states[:6]:
        want = []
        for x, y in u._action_xy:
            new, _ = rules.apply(rec.world, u.workspace, x, y)
            want.append(desc.find(new))
        assert np.array_equal(rec.outcomes, np.asarray(want))
    env.close()


def test_refine_empty_tells_apart_three_apart_pucks_by_whether_a_pick_can_be_joined() -> None:
    """Three apart pucks share a descriptor whether or not some pick leaves a pair that one
    placement of the held puck joins into a component; ``refine_empty`` keys them apart."""
    env = TaskSpec("component", num_pucks=3, resolution=56).make()
    u = env.unwrapped
    radii = np.full(3, 0.03)
    joinable = WorldState.on_table(np.array([[-0.12, -0.10], [0.03, -0.10], [0.15, 0.15]]), radii)
    unjoinable = WorldState.on_table(np.array([[-0.112, -0.1], [0.165, -0.128], [0.191, 0.167]]), radii)
    assert descriptor(joinable) == descriptor(unjoinable)
    plain = Descriptors(u.task.is_goal, u.workspace, u._action_xy)
    assert plain.key(joinable) == plain.key(unjoinable)
    refined = Descriptors(u.task.is_goal, u.workspace, u._action_xy, refine_empty=True)
    assert refined.key(joinable) != refined.key(unjoinable)

    # every pick of the unjoinable state leaves the same kind of holding state; one of the
    # joinable state's picks leaves one from which a placement makes the component
    picks = {name: refined.key(state)[1] - {("self",)} for name, state in
             (("joinable", joinable), ("unjoinable", unjoinable))}
    assert len(picks["unjoinable"]) == 1 and len(picks["joinable"]) == 2
    env.close()


def test_descriptor_ignores_puck_order() -> None:
    env = _env()
    env.reset(seed=3)
    s = env.unwrapped.state
    perm = np.array([2, 0, 1])
    inv = np.argsort(perm)
    support = np.where(s.support[perm] >= 0, inv[np.maximum(s.support[perm], 0)], -1)
    held = -1 if s.held < 0 else int(inv[s.held])
    t = WorldState(s.positions[perm].copy(), s.radii[perm].copy(), support, s.levels[perm].copy(), held)
    assert descriptor(s) == descriptor(t)
    env.close()


def refused(capsys, *flags: str) -> str:
    """The error ``parse_args`` exits with for ``--quick`` and ``flags``."""
    with pytest.raises(SystemExit):
        parse_args(["--quick", *flags])
    return capsys.readouterr().err


TINY = GBenchConfig(tasks=("stack",), resolutions=(RES,), steps=(3,), train_states=16, heldout_states=4,
                    pairs_per_state=4, episodes=2, batch_size=8, thresholds=(0.5, 0.9),
                    confidence_rules=("ours", "original"), policy_block_areas=(1, 8), prior_corrected=True,
                    variants=(Variant(),
                              Variant(deduplicate=False, selection="original", max_eval_pairs=None),
                              Variant(classifier="drn_ensemble3"),
                              Variant(warm_from=3)))


@pytest.fixture(scope="module")
def tiny() -> dict:
    config = TINY
    partials: list[int] = []
    summary = run_benchmark(config, progress=lambda _: None,
                            on_result=lambda so_far: partials.append(len(so_far["results"])))
    assert partials == [1, 2, 3, 4]  # the summary so far after each g, e.g. to write it
    return summary


def test_the_oracle_scores_one(tiny) -> None:
    ref = tiny["references"][0]
    assert ref["num_sa_blocks"] == 5  # stack(3): one block per abstract next state
    oracle = ref["oracle"]
    held = oracle["heldout"]["None"]
    assert held["balanced_accuracy"] == 1.0 and held["accuracy"] == 1.0
    for row in held["by_threshold"]:
        assert row["confident_wrong_rate"] == 0.0 and row["states_with_confident_wrong"] == 0.0
        assert all(v == 0.0 for v in row["block_set_error"].values())
        assert row["counted_share"]["original"] == 1.0
    assert [(run["confidence_rule"], run["min_block_area"]) for run in oracle["policy"]] == \
        [("ours", 1), ("original", 1), ("ours", 8), ("original", 8)]  # one g, scored under each area
    for run in oracle["policy"][:2]:
        assert run["success_rate"] == 1.0
        assert run["wrong_block_share"] == 0.0 and run["unknown_outcome_share"] == 0.0
        assert run["suboptimal_share"] == 0.0 and run["missed_best_share"] == 0.0  # every step the best block


def test_a_trained_g_has_numbers_in_range(tiny) -> None:
    results = tiny["results"]
    assert [r["variant_name"] for r in results] == ["dedup=on,sel=ours,eval_pairs=2000",
                                                    "dedup=off,sel=original,eval_pairs=all",
                                                    "dedup=on,sel=ours,eval_pairs=2000,g=drn_ensemble3",
                                                    "dedup=on,sel=ours,eval_pairs=2000,warm_from=3"]
    for r in results:
        assert r["train"]["core_seconds"] > 0 and r["train"]["wall_seconds"] > 0
        assert r["train"]["steps_run"] in (3, [3, 3, 3])
        held = r["heldout"]["None"]
        assert 0.0 <= held["balanced_accuracy"] <= 1.0 and 0.0 <= held["accuracy"] <= 1.0
        assert held["pixels"] == 4 * RES * RES
        for row in held["by_threshold"]:
            for key in ("confident_wrong_rate", "states_with_confident_wrong"):
                assert 0.0 <= row[key] <= 1.0
            assert all(0.0 <= v <= 1.0 for v in row["block_set_error"].values())
        for run in r["policy"]:
            assert 0.0 <= run["success_rate"] <= 1.0 and run["steps"] >= run["episodes"]
            assert 0.0 <= run["wrong_block_share"] + run["unknown_outcome_share"] <= 1.0
            assert 0.0 <= run["missed_best_share"] <= run["suboptimal_share"] <= 1.0
    dedup_on, dedup_off, ensemble, warm = results
    assert ensemble["train"]["members"] == 3 and len(ensemble["train"]["temperature"]) == 3
    assert dedup_on["train"]["previous_fit_core_seconds"] is None
    assert warm["train"]["previous_fit_core_seconds"] > 0  # the reward-partition fit, charged apart
    assert warm["train"]["train_config"]["warm_steps"] == 3 and warm["train"]["warm_tensors"] > 0
    assert "reward_fit" not in dedup_on  # only a warm variant has a first fit on the reward partition
    fit = warm["reward_fit"]
    assert fit["pixels"] == held["pixels"] and set(fit["per_block_recall"]) <= {0, 1}
    assert 0.0 <= fit["balanced_accuracy"] <= 1.0
    assert all(0.0 <= v <= 1.0 for row in fit["by_threshold"] for v in row["block_set_error"].values())
    assert dedup_off["train"]["num_duplicates_dropped"] == 0
    for r in results:  # the same g read under its fit's block frequencies: the same pixels, its own numbers
        pc = r["prior_corrected"]["heldout"]["None"]
        assert pc["pixels"] == held["pixels"] and 0.0 <= pc["balanced_accuracy"] <= 1.0
        assert len(r["prior_corrected"]["policy"]) == len(r["policy"])
    assert set(warm["reward_fit_prior_corrected"]["per_block_recall"]) <= {0, 1}
    assert "reward_fit_prior_corrected" not in dedup_on
    ref = tiny["references"][0]
    assert ref["repeated_pairs"] > 0  # every added repeat is dropped, besides natural ones
    assert dedup_on["train"]["num_duplicates_dropped"] >= ref["repeated_pairs"]


def test_policy_of_an_oracle_matches_the_quotient_values_on_stairs() -> None:
    config = GBenchConfig.quick(tasks=("stairs",), resolutions=(RES,), train_states=16, heldout_states=2)
    env, reference, data, info = prepare("stairs", RES, config)
    oracle = OracleClassifier(RES * RES, reference.num_blocks)
    run = evaluate_policy(oracle, env, reference, episodes=3, seed=1, confidence_rule="ours", threshold=0.9,
                          oracle=oracle)
    assert run["success_rate"] == 1.0 and run["wrong_block_share"] == 0.0 and run["suboptimal_share"] == 0.0
    env.close()


def test_a_policy_that_misses_the_best_block_is_read_as_missing_it() -> None:
    """An oracle that never shows the goal block (its pixels read as the least valuable block's):
    where the goal is on offer the policy takes a worse block while g is right where it acts."""
    config = GBenchConfig.quick(tasks=("stack",), resolutions=(RES,), train_states=16, heldout_states=2)
    env, reference, data, info = prepare("stack", RES, config)
    goal = int(np.argmax(reference.values.block_q))

    class HidingOracle(OracleClassifier):
        def register(self, heightmap, holding, labels):
            labels = np.asarray(labels).copy()
            other = int(np.argmin(reference.values.block_q))
            labels[labels == goal] = other
            super().register(heightmap, holding, labels)

    oracle = HidingOracle(RES * RES, reference.num_blocks)
    run = evaluate_policy(oracle, env, reference, episodes=3, seed=1, confidence_rule="ours", threshold=0.9,
                          oracle=oracle)
    assert run["success_rate"] < 1.0
    assert run["missed_best_share"] > 0.0
    env.close()


def test_cli_flags_select_the_switches() -> None:
    config, out, _, _ = parse_args(["--quick", "--tasks", "stack,stairs", "--steps", "3,6", "--resolutions", "32",
                              "--episodes", "1", "--seed", "4", "--deduplicate", "on,off",
                              "--selection", "original", "--max-eval-pairs", "none",
                              "--confidence-rules", "ours,original_exclude", "--eval-precisions", "none,fp32",
                              "--prior-corrected", "--out", "/tmp/x.json"])
    assert config.prior_corrected and not parse_args(["--quick"])[0].prior_corrected
    assert config.tasks == ("stack", "stairs") and config.steps == (3, 6) and config.resolutions == (32,)
    assert config.episodes == 1 and config.seed == 4 and str(out) == "/tmp/x.json"
    assert [(v.deduplicate, v.selection, v.max_eval_pairs) for v in config.variants] == \
        [(True, "original", None), (False, "original", None)]
    assert config.confidence_rules == ("ours", "original_exclude")
    assert config.eval_precisions == (None, "fp32")


def test_cli_classifier_and_patience_flags_make_variants_and_bad_names_are_refused(capsys) -> None:
    config, _, _, _ = parse_args(["--quick", "--classifiers", "drn,drn_coord", "--patience", "200",
                            "--acting-rules", "proportional,neighbour_agreement"])
    assert [(v.classifier, v.patience) for v in config.variants] == [("drn", 200), ("drn_coord", 200)]
    assert config.acting_rules == ("proportional", "neighbour_agreement")
    assert "'resnet'" in refused(capsys, "--classifiers", "resnet")
    assert "'vote'" in refused(capsys, "--acting-rules", "vote")
    assert parse_args(["--quick", "--policy-block-areas", "1,8"])[0].policy_block_areas == (1, 8)
    with pytest.raises(SystemExit):
        parse_args(["--quick", "--policy-block-areas", "0"])
    assert "got 0" in capsys.readouterr().err


def test_merge_joins_runs_and_tabulates_every_g(tiny, tmp_path, capsys) -> None:
    """--merge trains nothing: it joins results files (one per task, say) and prints one table."""
    import json

    from benchmarks.g_accuracy import main, merge, markdown_rows

    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(tiny))
    b.write_text(json.dumps({**tiny, "results": tiny["results"][:1], "complete": False}))
    merged = merge([json.loads(a.read_text()), json.loads(b.read_text())])
    assert [r["run"] for r in merged["results"]] == [0, 0, 0, 0, 1]
    assert [run["complete"] for run in merged["runs"]] == [True, False]
    rows = markdown_rows(merged)
    assert len(rows) == 2 + 5 and rows[2].startswith("| stack | 32 | ")
    main(["--merge", str(a), str(b), "--out", str(tmp_path / "g.json")])
    assert json.loads((tmp_path / "g.json").read_text())["results"][4]["run"] == 1
    assert (tmp_path / "g.png").stat().st_size > 1000
    assert "| stack | 32 |" in capsys.readouterr().out


def test_a_cached_warm_fit_gives_what_refitting_it_gives() -> None:
    """The benchmark fits a warm variant's reward partition once for all step budgets; a refit
    from the cached copy must predict exactly what a refit after a fresh first fit predicts."""
    import torch

    from benchmarks.g_accuracy import train_g

    config = GBenchConfig(tasks=("stack",), resolutions=(RES,), steps=(3,), train_states=16, heldout_states=4,
                          pairs_per_state=4, episodes=2, batch_size=8)
    env, reference, data, _ = prepare("stack", RES, config)
    variant = Variant(warm_from=3)
    fresh, _ = train_g(data, reference, env, 4, variant, config, seed=0)
    cache: dict = {}
    train_g(data, reference, env, 2, variant, config, seed=0, warm_fits=cache)
    cached, info = train_g(data, reference, env, 4, variant, config, seed=0, warm_fits=cache)
    assert info["train_config"]["warm_steps"] == 4 and info["previous_fit_core_seconds"] > 0
    for a, b in zip(fresh.model.state_dict().values(), cached.model.state_dict().values()):
        assert torch.equal(a, b)
    env.close()


def test_experience_pairs_are_the_actions_the_episodes_took() -> None:
    """pairs="experience": one pair per training state, the action its episode took, labelled by
    the world rules; whole scripted episodes make few no-ops, and scripted_epsilon 1 (uniform
    pixels) many more."""
    config = GBenchConfig(tasks=("stack",), resolutions=(RES,), steps=(3,), train_states=40, heldout_states=4,
                          duplicate_fraction=0.0, pairs="experience", scripted_prob=1.0)
    env, reference, data, info = prepare("stack", RES, config)
    taken = [r.action for r in data.train_records if reference.labels(r)[r.action] >= 0]
    assert data.actions.tolist() == taken and info["train_pairs"] == len(taken) > 30
    assert data.labels.tolist() == [int(reference.labels(r)[r.action]) for r in data.train_records
                                    if reference.labels(r)[r.action] >= 0]

    def noop_share(epsilon: float) -> float:
        u = env.unwrapped
        desc = Descriptors(u.task.is_goal, u.workspace, u._action_xy)
        recs = generate_states(env, 60, make_rng(5), desc, 1.0, whole_episodes=True, scripted_epsilon=epsilon)
        return float(np.mean([r.outcomes[r.action] == r.desc for r in recs]))

    assert noop_share(0.0) < 0.1 < noop_share(1.0)
    env.close()


def test_bad_pair_settings_are_refused_by_name(capsys) -> None:
    with pytest.raises(ValueError, match="0.2"):
        GBenchConfig(scripted_epsilon=0.2)  # only experience pairs have scripted episodes
    with pytest.raises(ValueError, match="'uniform'"):
        GBenchConfig(pairs="uniform")
    config, _, _, _ = parse_args(["--quick", "--pairs", "experience", "--scripted-epsilon", "0.2",
                               "--scripted-prob", "0.5"])
    assert (config.pairs, config.scripted_epsilon, config.scripted_prob) == ("experience", 0.2, 0.5)
    with pytest.raises(SystemExit):
        parse_args(["--quick", "--scripted-epsilon", "1.5", "--pairs", "experience"])
    assert "1.5" in capsys.readouterr().err


def test_lr_drops_make_a_named_variant_whose_fits_use_them_and_bad_ones_are_refused(capsys) -> None:
    config, _, _, _ = parse_args(["--quick", "--steps", "30", "--lr-drops", "0.6,0.9"])
    variant = config.variants[0]
    assert variant.lr_drops == (0.6, 0.9) and variant.name.endswith("lr_drops=0.6/0.9")
    assert variant.to_dict()["lr_drops"] == [0.6, 0.9]
    assert "lr_drops" not in Variant().to_dict()  # off: the files written before the field compare equal
    assert "0.9, 0.6" in refused(capsys, "--steps", "30", "--lr-drops", "0.9,0.6")
    assert "milestones" in refused(capsys, "--steps", "3", "--lr-drops", "0.3,0.4")
    # the benchmark's untimed first fit (3 steps) must not take the variant's drops
    config = dataclasses.replace(TINY, steps=(10,), variants=(Variant(lr_drops=(0.6, 0.9)),), oracle=False,
                                 prior_corrected=False, policy_block_areas=None)
    (result,) = run_benchmark(config, progress=lambda _: None)["results"]
    assert list(result["train"]["train_config"]["lr_milestones"]) == [6, 9]
    assert result["variant"]["lr_drops"] == [0.6, 0.9]


def test_a_symmetry_vote_scores_the_same_fit_a_second_time_without_touching_it() -> None:
    config = dataclasses.replace(TINY, steps=(6,), variants=(Variant(augment="d4"),), oracle=False,
                                 prior_corrected=False, policy_block_areas=None, symmetry_vote=True)
    assert parse_args(["--quick", "--symmetry-vote"])[0].symmetry_vote
    assert "symmetry_vote" not in _jsonable(TINY)  # off: the files written before the field compare equal
    (result,) = run_benchmark(config, progress=lambda _: None)["results"]
    plain, vote = result["heldout"]["None"], result["symmetry_vote"]["heldout"]["None"]
    assert 0.0 <= vote["balanced_accuracy"] <= 1.0 and vote["pixels"] == plain["pixels"]
    assert vote["balanced_accuracy"] != plain["balanced_accuracy"]  # eight views of an untrained g disagree
    assert len(result["symmetry_vote"]["policy"]) == len(result["policy"])
    env = TaskSpec("stack", num_pucks=3, resolution=RES).make()
    clf = make_classifier("drn", env, TrainConfig(steps=1))
    copy_ = voted(clf)
    assert copy_.symmetry_votes and not clf.symmetry_votes
    with pytest.raises(ValueError, match="TreeClassifier"):
        voted(make_classifier("tree", env))
    env.close()


def test_step_budgets_a_fit_cannot_run_are_refused_before_any_labelling(capsys) -> None:
    assert "[1]" in refused(capsys, "--steps", "1")
    assert "warm_from 2" in refused(capsys, "--warm-from", "2")
    config, _, _, _ = parse_args(["--quick", "--steps", "2", "--warm-from", "5"])  # short warm refits run
    assert config.steps == (2,) and config.variants[0].warm_from == 5
    with pytest.raises(ValueError, match="0"):
        GBenchConfig(steps=(0,), variants=(Variant(warm_from=5),))


def test_a_resumed_run_trains_only_the_g_it_lacks_and_gives_the_uninterrupted_results(tiny, monkeypatch) -> None:
    """A run stopped after two of its four g resumes from its partial summary: it re-labels the
    data (same seed, same pairs), trains the last two, and ends with the uninterrupted run's numbers."""
    import json

    import benchmarks.g_accuracy as ga

    partial = json.loads(json.dumps({**tiny, "results": tiny["results"][:2]}))
    trained: list[str] = []
    real_train = ga.train_g
    monkeypatch.setattr(ga, "train_g", lambda *a, **k: (trained.append(a[4].name), real_train(*a, **k))[1])
    resumed = run_benchmark(TINY, progress=lambda _: None, earlier=partial)
    assert trained[1:] == [r["variant_name"] for r in tiny["results"][2:]]  # [0]: the untimed warm-up fit
    assert [r["variant_name"] for r in resumed["results"]] == [r["variant_name"] for r in tiny["results"]]
    for a, b in zip(json.loads(json.dumps(resumed["results"])), json.loads(json.dumps(tiny["results"]))):
        assert a["heldout"] == b["heldout"] and a["policy"] == b["policy"]


def test_a_fit_stopped_part_way_resumes_from_its_progress_to_the_uninterrupted_results(tiny, monkeypatch,
                                                                                     tmp_path) -> None:
    """The session ends in the middle of the first g's fit: the fit's progress file is left, and
    the next run continues that fit from it (its stopped session's core-seconds added) and ends
    with the uninterrupted run's numbers, leaving no progress file behind."""
    import json

    import abstraction.classifiers.training as training
    import benchmarks.g_accuracy as ga

    class Stopped(Exception):
        pass

    stem = ga.fit_progress_stem(tmp_path / "g.json")
    monkeypatch.setattr(ga, "FIT_SAVE_SECONDS", 0.0)  # a save after every step
    saves: list[int] = []
    real_save = training.save_fit_progress

    def save_then_stop(path, key, progress):
        real_save(path, key, progress)
        saves.append(progress.step)
        if len(saves) == 2:
            raise Stopped

    with pytest.MonkeyPatch.context() as mp, pytest.raises(Stopped):
        mp.setattr(training, "save_fit_progress", save_then_stop)
        run_benchmark(TINY, progress=lambda _: None, fit_progress=stem)
    left = list(stem.parent.glob(f"{stem.name}.fit-*"))
    assert saves == [1, 2] and len(left) == 1
    resumed = run_benchmark(TINY, progress=lambda _: None, fit_progress=stem)
    assert not list(stem.parent.glob(f"{stem.name}.fit-*"))
    assert resumed["results"][0]["train"]["resumed_core_seconds"] > 0
    assert all(r["train"]["resumed_core_seconds"] == 0 for r in resumed["results"][1:])
    assert all(r["machine"]["cpu_auto_precision"] in ("bf16", "fp32") for r in resumed["results"])
    for a, b in zip(json.loads(json.dumps(resumed["results"])), json.loads(json.dumps(tiny["results"]))):
        assert a["heldout"] == b["heldout"] and a["policy"] == b["policy"]


def test_a_finished_task_is_not_relabelled_and_other_settings_are_refused(tiny, monkeypatch, tmp_path) -> None:
    import json

    import benchmarks.g_accuracy as ga

    monkeypatch.setattr(ga, "prepare", lambda *a, **k: pytest.fail("a finished (task, resolution) was relabelled"))
    again = run_benchmark(TINY, progress=lambda _: None, earlier=tiny)
    assert again["results"] == tiny["results"] and again["references"] == tiny["references"]
    out = tmp_path / "g.json"
    out.write_text(json.dumps({**tiny, "complete": False}))
    with pytest.raises(SystemExit, match="other settings .*steps"):
        ga.main(["--quick", "--steps", "7", "--out", str(out), "--resume"])


def test_the_inputs_ceiling_is_scored_like_a_g_without_training_one(capsys) -> None:
    """``--no-g --image-ceiling``: the Bayes classifier of (height map, hand flag), estimated from
    posterior draws, is scored on the held-out states; no g is trained. The image tells less than
    the exact visible pucks, and on component the unseen held radius leaves placements that no
    classifier of the input gets right (the oracle, which sees the world state, scores 1)."""
    config, _, _, _ = parse_args(["--quick", "--tasks", "component", "--no-g", "--image-ceiling", "6",
                                  "--heldout-states", "12", "--boundary-jitters", "1"])
    assert config.variants == () and config.image_ceiling == 6
    written: list[int] = []
    summary = run_benchmark(config, progress=lambda _: None,
                            on_result=lambda so_far: written.append(len(so_far["references"])))
    assert summary["results"] == [] and written == [1]  # written once its task is scored
    ref = summary["references"][0]
    assert ref["oracle"]["heldout"]["None"]["balanced_accuracy"] == 1.0
    ceiling = ref["image_ceiling"]
    assert ceiling["draws"] == 6
    for name in ("held_radius", "image"):
        c = ceiling[name]
        assert 0.0 <= c["unlabelled_share"] <= 1.0
        assert 0.0 < c["balanced_accuracy"] <= 1.0 and 0.0 < c["balanced"]["balanced_accuracy"] <= 1.0
        assert [row["T_c"] for row in c["by_threshold"]] == list(config.thresholds)
    assert ceiling["held_radius"]["accuracy"] < 1.0
    for rule in (ceiling["image"], ceiling["image"]["balanced"]):  # scored by boundary class too
        assert sum(rule["boundary"]["pixels"]) == rule["pixels"] == sum(ref["boundary"]["pixels"])
    assert summary["config"]["image_ceiling"] == 6
    # off, the field stays out of the file, as in every file written before it (--resume compares)
    assert "image_ceiling" not in run_benchmark(dataclasses.replace(config, image_ceiling=0, tasks=()),
                                                progress=lambda _: None)["config"]
    assert "-1" in refused(capsys, "--image-ceiling", "-1")
    assert "nothing to measure" in refused(capsys, "--no-g", "--no-oracle")


def test_boundary_classes_find_rims_and_count_g_errors_per_class(capsys) -> None:
    """``--boundary-jitters``: every held-out pixel is classed by the smallest listed distance at
    which moving the pucks changes its true block. On the stack task a hand-empty state's picks
    change block only near a rim: pixels several pixels from every puck keep theirs, some rim
    pixels change within half a pixel, and g's errors are counted per class and block."""
    config = dataclasses.replace(TINY, steps=(3,), variants=(Variant(),), oracle=False, prior_corrected=False,
                                 policy_block_areas=None, episodes=1, heldout_states=6,
                                 boundary_jitters=(0.5, 2.0), boundary_draws=3)
    env, reference, data, _ = prepare("stack", RES, config)
    from benchmarks.g_accuracy import boundary_classes

    classes = boundary_classes(env, reference, data, config)
    assert classes.shape == data.held_labels.shape
    assert ((classes == -1) == (data.held_labels < 0)).all()
    ws = env.unwrapped.workspace
    xy = np.asarray(env.unwrapped._action_xy)
    empty = [h for h, rec in enumerate(data.held) if rec.holding == 0]
    assert empty
    for h in empty:
        world = data.held[h].world
        rim = np.min([np.abs(np.hypot(*(xy - world.positions[i]).T) - world.radii[i])
                      for i in range(world.num_pucks)], axis=0)
        far = rim > 2.0 * ws.pixel_size + 2 * ws.pixel_size  # beyond any move's reach, plus a pixel's rendering
        assert (classes[h][far & (classes[h] >= 0)] == 2).all()
    assert (classes == 0).any()  # some rim pixel changes within half a pixel
    (result,) = run_benchmark(config, progress=lambda _: None)["results"]
    boundary = result["boundary"]
    assert boundary["classes"] == ["changes at 0.5 px", "changes at 2 px", "unchanged at 2 px"]
    assert sum(boundary["pixels"]) == result["heldout"]["None"]["pixels"]
    assert abs(sum(boundary["error_share"]) - 1.0) < 1e-9
    assert all(r is None or 0.0 <= r <= 1.0 for r in boundary["error_rate"])
    assert sum(sum(b["pixels"]) for b in boundary["per_block"].values()) == sum(boundary["pixels"])
    assert "boundary_jitters" not in _jsonable(TINY)  # off: the files written before the field compare equal
    assert parse_args(["--quick", "--boundary-jitters", "0.5,1"])[0].boundary_jitters == (0.5, 1.0)
    with pytest.raises(ValueError, match="positive and increasing"):
        dataclasses.replace(TINY, boundary_jitters=(2.0, 1.0))
    env.close()


def test_boundary_pairs_add_pairs_near_a_change_of_block() -> None:
    """``--pairs boundary`` (a diagnostic): the designed pairs plus ``pairs_per_state // 2`` per
    state among the pixels whose block changes within the smaller jitters; the held-out states are
    the designed run's; one jitter is refused by name."""
    base = dataclasses.replace(TINY, variants=(), oracle=False, boundary_jitters=(0.5, 2.0), boundary_draws=2)
    _, _, designed, _ = prepare("stack", RES, base)
    env, reference, near_data, _ = prepare("stack", RES, dataclasses.replace(base, pairs="boundary"))
    extra = len(near_data.labels) - len(designed.labels)
    assert 0 < extra <= len(designed.train_records) * (base.pairs_per_state // 2) * (1 + base.duplicate_fraction) + 1
    assert [r.world.positions.tolist() for r in near_data.held] == [r.world.positions.tolist() for r in designed.held]
    with pytest.raises(ValueError, match="two or more boundary_jitters"):
        dataclasses.replace(TINY, pairs="boundary", boundary_jitters=(1.0,))
    env.close()
