"""scripts/record.py writes a rerun recording of real episodes, atomically."""

import pytest

from scripts import record


def test_record_scripted_episodes(tmp_path, capsys):
    one, three = tmp_path / "one.rrd", tmp_path / "three.rrd"
    assert record.main(["--episodes", "1", "--out", str(one), "--seed", "3"]) == 0
    assert "success 100%" in capsys.readouterr().out
    assert record.main(["--episodes", "3", "--out", str(three), "--seed", "3"]) == 0
    assert one.read_bytes()[:4] == b"RRF2" and three.read_bytes()[:4] == b"RRF2"
    assert three.stat().st_size > one.stat().st_size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.rrd", "three.rrd"]  # nothing partial


def test_record_random_policy_grid(tmp_path):
    out = tmp_path / "grid.rrd"
    assert record.main(["--env", "pucks/GridStack-v0", "--policy", "random", "--episodes", "2", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000


def test_record_rejects_unknown_env(tmp_path, capsys):
    with pytest.raises(SystemExit):
        record.main(["--env", "pucks/Tower-v9", "--out", str(tmp_path / "x.rrd")])
    assert "pucks/Tower-v9" in capsys.readouterr().err
