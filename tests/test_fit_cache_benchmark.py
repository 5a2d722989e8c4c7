"""The fit-cache benchmark runs end to end on a tiny budget and measures a real reuse."""

from __future__ import annotations

import json

from benchmarks.fit_cache import main


def test_the_benchmark_times_a_fit_and_its_reuse_and_writes_the_rows(tmp_path):
    out = tmp_path / "fit_cache.json"
    doc = main(["--steps", "6", "--states", "12", "--pairs", "120", "--blocks", "3", "--resolutions", "16",
                "--json", str(out)])
    [row] = doc["rows"]
    assert row["resolution"] == 16 and row["steps"] == 6
    assert not row["fit_was_reused"] and row["reused_was_reused"]  # the second fit came from the cache
    assert row["key_s"] > 0 and row["fit_s"] > 0 and row["reused_s"] > 0 and row["cache_file_mb"] > 0
    assert json.loads(out.read_text()) == json.loads(json.dumps(doc))
