"""A replay from Python, reading its metrics and trajectory: the paper's Figure 7 (a roll of
the object in the bimanual mode).

    python examples/replay_from_python.py [--out out/fig7]
"""

from __future__ import annotations

import argparse

import numpy as np

from coopmanip.experiments.replay import replay


def main(out: str | None = None) -> dict:
    res = replay("fig7_roll", out, plots=out is not None, progress=False)
    tr = res.trajectory
    # the trajectory: ground truth and estimates per control step, numpy arrays
    lift = float(tr.object_pos[:, 2].max() - tr.object_pos[0, 2])
    peak = float(np.nanmax(tr.internal_force))
    print(f"{res.script.name}: {len(tr.t) - 1} steps, {tr.t[-1]:.1f} s simulated; the object "
          f"rose {100 * lift:.1f} cm at most; peak internal force {peak:.1f} N")
    # the metrics document (what metrics.json holds) and the script's checks
    for c in res.checks:
        value = "-" if c.value is None else f"{c.value:.4g}"
        print(f"  {'pass' if c.passed else 'FAIL'}: {c.metric} ({c.where}) = {value} "
              f"<= {c.bound:g}")
    print("passed" if res.passed else "missed its checks")
    return {"passed": res.passed, "steps": len(tr.t) - 1, "peak_force": peak, "lift": lift,
            "checks": len(res.checks), "files": res.files}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="also write the outputs here")
    main(ap.parse_args().out)
