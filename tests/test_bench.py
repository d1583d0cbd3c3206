"""`coopmanip bench --quick` runs as a real process and writes every section's figures."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

from coopmanip.policies.script import shipped_scripts


def test_bench_quick_writes_speed_scaling_quality_and_peer(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "coopmanip.cli", "bench", "--quick", "--out",
                           str(out)], capture_output=True, text=True, timeout=900,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Speed" in proc.stdout and "Scaling" in proc.stdout
    doc = json.loads(out.read_text())
    assert doc["quick"] is True
    for section in ("speed", "scaling", "quality", "peer"):
        assert doc[section], section
    # every quality row (a shipped script replayed) met its script's checks: each bound of
    # each check has a measured value within it, and the row and the check say passed
    names = [row["script"] for row in doc["quality"]]
    assert len(names) >= 2 and set(names) <= set(shipped_scripts()), names
    for row in doc["quality"]:
        assert not row["termination"], (row["script"], row["termination"])
        assert row["checks"], row["script"]
        for check in row["checks"]:
            assert check["max"] and set(check["values"]) == set(check["max"]), check
            for metric, bound in check["max"].items():
                value = check["values"][metric]
                assert value is not None and value <= bound, (row["script"], metric, value)
            assert check["passed"], (row["script"], check)
        assert row["passed"], row["script"]
    for row in doc["speed"]:
        # env and bare physics measured side by side, and the env is slower than bare physics
        assert row["env_rtf"] > 0 and row["bare_rtf"] > row["env_rtf"], row
        assert math.isfinite(row["ik_ms_p50"])
    assert (tmp_path / "bench.md").exists()


def test_merge_keeps_the_sections_a_rerun_does_not_measure():
    """``bench --only quality --merge``: the other sections stay, and each says which run it is."""
    import pytest

    from coopmanip.bench import _merged, _reruns
    from coopmanip.errors import ConfigError

    def run(started, **sections):
        return {"quick": False, "started": started, "wall_s": 60.0, "load_start": [0.5],
                "load_end": [0.7], "machine": {"cpus": 2}, "sections": list(sections),
                **sections}

    old = run("2026-01-01T00:00:00", speed=[1], quality=[2])
    new = run("2026-02-01T00:00:00", quality=[3])
    out = _merged(old, new)
    assert out["speed"] == [1] and out["quality"] == [3] and out["sections"] == ["speed", "quality"]
    assert out["started"] == old["started"]
    assert out["section_runs"]["speed"]["started"] == old["started"]
    assert out["section_runs"]["quality"]["started"] == new["started"]
    assert "the quality section from a rerun of 2026-02-01" in _reruns(out)
    assert "speed" not in _reruns(out)
    with pytest.raises(ConfigError, match="one kind"):
        _merged(old, {**new, "quick": True})


def test_the_peer_script_is_a_file_run_by_the_peer_interpreter():
    """The robosuite measurement is its own file, run by the given interpreter (here one
    without robosuite: the run fails and the row says why, naming robosuite)."""
    import sys

    from coopmanip import bench

    assert bench.PEER_SCRIPT.is_file()
    assert "import coopmanip" not in bench.PEER_SCRIPT.read_text()
    row = bench.peer(quick=True, python=sys.executable)
    assert row["measured"] is False
    assert "robosuite" in row["reason"] and "ModuleNotFoundError" in row["reason"]
