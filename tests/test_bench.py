"""`coopmanip bench --quick` runs as a real process and writes every section's figures."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys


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
    for row in doc["speed"]:
        # env and bare physics measured side by side, and the env is slower than bare physics
        assert row["env_rtf"] > 0 and row["bare_rtf"] > row["env_rtf"], row
        assert math.isfinite(row["ik_ms_p50"])
    assert (tmp_path / "bench.md").exists()
