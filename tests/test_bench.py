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
    # the speed targets: one entry per bench-measured target, judged on the run's own rows
    rows = {(r["scene"], r["fidelity"]): r for r in doc["speed"]
            if r["terrain"] == "flat" and r["grasp"] == "weld"
            and r["localisation"] == "optitrack" and r["estimator"] == "kalman"}
    targets = doc["targets"]
    assert [t["measure"] for t in targets] == ["rtf", "rtf", "rtf", "env/bare", "x robosuite"]
    for t in targets:
        row = rows[(t["scene"], t["fidelity"])]
        if t["measure"] == "rtf":
            assert t["value"] == row["env_rtf"]
        elif t["measure"] == "env/bare":
            assert math.isclose(t["value"], row["env_rtf"] / row["bare_rtf"])
        elif doc["peer"].get("measured"):
            # the median of the alternating blocks, each ours over robosuite's
            blocks = doc["peer"]["blocks"]
            assert blocks and t["value"] == doc["peer"]["ratio"]
            for b in blocks:
                assert math.isclose(b["ratio"], b["fixed_pair_steps_per_s"]
                                    / b["robosuite_steps_per_s"])
        else:
            assert t["value"] is None and t["met"] is None
        if t["value"] is not None:
            assert t["met"] == (t["value"] >= t["target"])
    assert "### Speed targets" in (tmp_path / "bench.md").read_text()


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


def _row(scene, fidelity, steps_per_s, physics_share, bare_rtf, **kw):
    return {"scene": scene, "fidelity": fidelity, "estimator": "kalman", "terrain": "flat",
            "grasp": "weld", "localisation": "optitrack", "env_steps_per_s": steps_per_s,
            "env_rtf": 0.05 * steps_per_s, "physics_share": physics_share, "bare_rtf": bare_rtf,
            **kw}


def test_speed_targets_judge_each_target_and_say_how_much_faster_the_rest_must_run():
    """The targets table on a hand-made result: each verdict, and how many times faster the
    step's non-physics part must run for the target, worked out here by hand."""
    from coopmanip.bench import SPEED_TARGETS, speed_targets, targets_table

    result = {
        "speed": [
            # a gait row on the trunk estimator's free joint comes first: not the default row
            _row("paper-real", "gait", 999.0, 0.5, 400.0, estimator="ground-truth"),
            # 100 steps/s: 10 ms a step, 5x real time; 20% physics (2 ms)
            _row("paper-real", "gait", 100.0, 0.2, 50.0),
            _row("paper-real", "ideal", 1200.0, 0.1, 600.0),  # 60x: met
            _row("trio", "gait", 100.0, 0.9, 6.0),  # physics alone 9 ms of the 3.3 ms allowed
            _row("fixed-pair", "any", 1000.0, 0.1, 400.0),
        ],
        "peer": {"measured": True, "env_steps_per_s": 50.0},
    }
    out = {(t["scene"], t["fidelity"], t["measure"]): t
           for t in speed_targets(result, {"ppo_over_env": 0.85})}
    assert len(out) == len(SPEED_TARGETS)
    gait = out[("paper-real", "gait", "rtf")]
    # 20x needs a 2.5 ms step; the physics keeps its 2 ms, so the 8 ms rest must fit in 0.5 ms
    assert gait["value"] == 5.0 and gait["met"] is False and gait["factor"] == 4.0
    assert math.isclose(gait["controllers_factor"], 16.0)
    ratio = out[("paper-real", "gait", "env/bare")]
    # env/bare 0.1 against 0.3: a step of 10 / 3 ms, the rest 8 ms into 4 / 3 ms
    assert math.isclose(ratio["value"], 0.1) and math.isclose(ratio["controllers_factor"], 6.0)
    ideal = out[("paper-real", "ideal", "rtf")]
    assert ideal["met"] is True and ideal["factor"] == 1.0
    trio = out[("trio", "gait", "rtf")]
    assert trio["met"] is False and trio["controllers_factor"] is None  # the physics alone is over
    pair = out[("fixed-pair", "any", "x robosuite")]
    # 20x robosuite: met; 1000 steps/s against 15 x 50 = 750
    assert pair["value"] == 20.0 and pair["met"] is True
    assert out[("", "ideal", "of the envs' rate")]["met"] is True
    text = targets_table(list(out.values()))
    assert "not met (4.0x short)" in text and "16.0x faster" in text and "85%" in text
    # no peer measurement, no throughput file: those rows are not measured, not judged
    bare = speed_targets({"speed": result["speed"], "peer": {"measured": False}})
    assert [t["met"] for t in bare if t["measure"] in ("x robosuite", "of the envs' rate")] == [
        None, None]
    assert targets_table(bare).count("not measured") == 2
