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
