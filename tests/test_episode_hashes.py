"""Episodes are bit-identical to the recorded fingerprints (see tests/episode_hash.py)."""

from __future__ import annotations

import json

import episode_hash as eh
import pytest


def _recorded() -> dict:
    if not eh.RESULTS.exists():
        pytest.skip("no fingerprints recorded: run python tests/episode_hash.py --record")
    rec = json.loads(eh.RESULTS.read_text())
    here = eh.stack()
    if {k: rec["stack"][k] for k in ("mujoco", "numpy", "machine")} != {
            k: here[k] for k in ("mujoco", "numpy", "machine")}:
        pytest.skip(f"fingerprints were taken on {rec['stack']}, this is {here}: floating point "
                    "may differ; re-record with python tests/episode_hash.py --record")
    return rec


@pytest.mark.parametrize("case", eh.cases())
def test_episode_is_bit_identical_to_its_fingerprint(case):
    rec = _recorded()
    assert rec["steps"] == eh.STEPS
    assert eh.run_case(case) == rec["hashes"][case], (
        f"{case}: the episode changed; if the change is intended, re-record the fingerprints "
        "and say why in the commit")
