"""benchmarks.dqn_greedy_probe: its counts of what greedy actions do, checked on known policies."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the gymnasium ids)
from agents.scripted import scripted_action
from benchmarks.dqn_greedy_probe import greedy_stats, main


class _Policy:
    def __init__(self, env, act) -> None:
        self.env, self._act = env, act

    def act(self, obs, epsilon: float = 0.0) -> int:
        return self._act(obs)


def test_greedy_stats_of_the_scripted_solver_and_of_a_bare_table_pixel() -> None:
    env = gym.make("pucks/Stack-v0", num_pucks=3, resolution=32)
    rng = np.random.default_rng(0)
    solver = greedy_stats(_Policy(env, lambda obs: scripted_action(env.unwrapped, rng)), env, [1, 2, 3])
    assert solver["goal"] == 1.0 and solver["two_stack"] == 1.0
    assert solver["pick_hit"] == 1.0 and solver["place_on_puck"] == 1.0
    assert solver["picks"] == solver["places"] == 6  # two picks and two places an episode

    def corner(obs) -> int:  # a table corner: never a puck (pucks lie inside the table)
        return 0
    idle = greedy_stats(_Policy(env, corner), env, [1, 2])
    assert idle == {"pick_hit": 0.0, "place_on_puck": 0.0, "picks": 40, "places": 0, "two_stack": 0.0, "goal": 0.0}
    env.close()


def test_the_script_trains_and_probes_on_schedule(tmp_path, capsys) -> None:
    out = tmp_path / "probe.json"
    res = main(["--steps", "90", "--every", "40", "--episodes", "2", "--resolution", "32", "--out", str(out)])
    steps = [p["env_steps"] for p in res["probes"]]
    assert steps[0] == 0 and steps[-1] == res["probes"][-1]["env_steps"] >= 90
    assert all(b - a >= 40 for a, b in zip(steps, steps[1:-1]))
    assert res["probes"][0]["epsilon"] == 1.0 and res["probes"][-1]["epsilon"] < 1.0
    assert json.loads(out.read_text())["probes"] == res["probes"]
    assert "greedy picks take a puck" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--every", "0"])
