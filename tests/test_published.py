"""Every measured figure the docs publish agrees with the results file it comes from.

README.md, docs/*.md and benchmarks/*.md carry their measured figures in generated blocks that
``coopmanip publish`` writes from ``benchmarks/results/*.json``; ``coopmanip publish --check``
(run here in process) fails on any block that differs, is missing or is unknown.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from coopmanip import publish
from coopmanip.cli import main
from coopmanip.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def test_every_published_figure_agrees_with_its_results_file():
    problems = publish.publish(ROOT, check=True)
    assert not problems, ("published figures disagree with benchmarks/results/ (run "
                          "`coopmanip publish`):\n" + "\n".join(problems))


def _copy_docs(dst: Path) -> None:
    for path in publish.doc_files(ROOT):
        out = dst / path.relative_to(ROOT)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, out)


def _block_text(text: str, name: str) -> tuple[int, int]:
    start = text.index(f"<!-- generated: {name} (coopmanip publish) -->")
    return start, text.index(publish.END, start)


def test_check_fails_when_one_published_number_is_edited(tmp_path, capsys):
    _copy_docs(tmp_path)
    readme = tmp_path / "README.md"
    text = readme.read_text()
    a, b = _block_text(text, "rl-reevaluation")
    block = text[a:b]
    row = next(ln for ln in block.splitlines() if ln.startswith("| ppo (trained on ideal) | carry "
                                                                 "| ideal |"))
    cells = row.split(" | ")
    cells[5] = "99.9 ± 2.7"  # the time to goal
    readme.write_text(text[:a] + block.replace(row, " | ".join(cells)) + text[b:])

    problems = publish.publish(tmp_path, check=True, results=RESULTS)
    assert len(problems) == 1
    assert problems[0].startswith("README.md:") and "'rl-reevaluation'" in problems[0]
    assert "99.9 ± 2.7" in problems[0]  # the diff shows the edited line
    # the command line says so too, and exits with 1
    shutil.copytree(RESULTS, tmp_path / "benchmarks" / "results")
    assert main(["publish", "--check", "--root", str(tmp_path)]) == 1
    assert "rl-reevaluation" in capsys.readouterr().out
    # publishing rewrites the block from the results; the check passes again
    assert main(["publish", "--root", str(tmp_path)]) == 0
    assert readme.read_text() == (ROOT / "README.md").read_text()
    assert main(["publish", "--check", "--root", str(tmp_path)]) == 0


def test_check_fails_on_an_edited_inline_figure_and_a_removed_block(tmp_path):
    _copy_docs(tmp_path)
    readme = tmp_path / "README.md"
    text = readme.read_text()
    a, b = _block_text(text, "ring-force")
    readme.write_text(text[:a] + text[a:b].replace(" N", " kN", 1) + text[b:])
    perf = tmp_path / "docs" / "performance.md"
    perf.write_text("## Performance\n\ntyped by hand: 99x real time\n")
    problems = publish.publish(tmp_path, check=True, results=RESULTS)
    assert any(p.startswith("README.md:") and "'ring-force'" in p for p in problems)
    assert any("'performance' is published nowhere" in p for p in problems)


def test_unknown_and_unclosed_blocks_are_errors():
    res = publish.Results(RESULTS)
    with pytest.raises(ConfigError, match="unknown generated block 'nope'"):
        publish.rewrite("<!-- generated: nope (coopmanip publish) -->x<!-- end generated -->",
                        res)
    with pytest.raises(ConfigError, match="has no"):
        publish.rewrite("a <!-- generated: ring-force (coopmanip publish) --> b", res)
    # Markdown would read a line that opens with the comment as raw HTML
    with pytest.raises(ConfigError, match="opens its line"):
        publish.rewrite("text\n  <!-- generated: ring-force (coopmanip publish) -->"
                        "<!-- end generated --> more\n", res)


def test_inline_and_block_forms(monkeypatch):
    monkeypatch.setitem(publish.BLOCKS, "one", lambda r: "1.5 N")
    monkeypatch.setitem(publish.BLOCKS, "two", lambda r: "| a |\n|---|")
    text = f"x {publish.wrap('one', 'old')} y\n\n{publish.wrap('two', 'old')}\n"
    new, changed = publish.rewrite(text, publish.Results(RESULTS))
    assert [c[0] for c in changed] == ["one", "two"]
    assert new == (f"x {publish.wrap('one', '1.5 N')} y\n\n"
                   f"{publish.wrap('two', '| a |' + chr(10) + '|---|')}\n")
    assert publish.rewrite(new, publish.Results(RESULTS)) == (new, [])


def test_published_sampling_of_the_internal_force_is_the_envs():
    """The docs say the internal force (and the slip test) is sampled on every fifth physics
    step, two samples per control step: hold the env to it."""
    from coopmanip.envs.teleop_env import CoopManipEnv

    env = CoopManipEnv(scene="fixed-pair")
    try:
        env.reset(seed=0)
        calls = {"wrenches": 0, "check_slip": 0}
        for name in calls:
            fn = getattr(env.grasp, name)

            def counted(*a, _fn=fn, _name=name, **k):
                calls[_name] += 1
                return _fn(*a, **k)

            setattr(env.grasp, name, counted)
        action = {"mode": 0, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)}
        for _ in range(3):
            env.step(action)
        assert env.n_sub == 10
        assert calls == {"wrenches": 6, "check_slip": 6}
    finally:
        env.close()
    assert "every fifth physics step" in publish.FORCE_SAMPLING


def test_the_rl_reevaluation_is_on_the_current_physics():
    """README calls the RL table a re-evaluation on the current physics step."""
    from coopmanip.controllers.bases import LeggedDriver
    from coopmanip.models.config import SceneConfig

    physics = json.loads((RESULTS / "rl.json").read_text())["reevaluation"]["physics"]
    assert physics == {"timestep_s": SceneConfig.timestep, "gait_hz": LeggedDriver.CONTROL_HZ}


def test_clopper_pearson():
    lo, hi = publish._clopper_pearson(50, 50)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 50), abs=1e-9)
    lo, hi = publish._clopper_pearson(5, 10)
    assert lo == pytest.approx(0.187086, abs=1e-5) and hi == pytest.approx(0.812914, abs=1e-5)


def test_fisher_exact():
    """The test the rl-linear sentence uses (values from scipy.stats.fisher_exact)."""
    assert publish._fisher_exact(49, 50, 50, 50) == pytest.approx(1.0)
    assert publish._fisher_exact(40, 50, 50, 50) == pytest.approx(0.0011868393451716574)
    assert publish._fisher_exact(3, 10, 9, 12) == pytest.approx(0.0835573095635015)


def test_transport_rows_ran_the_held_out_seeds_and_targets_are_judged_on_records():
    """Every Transport row ran the same held-out seeds (none a demonstration's), and the
    targets table says 'yes' exactly where the records reach the bound."""
    res = publish.Results(RESULTS)
    d = res("transport")
    lo, hi = d["eval_seeds"]
    seeds = list(range(lo, hi + 1))
    assert len(seeds) == d["episodes_per_row"]
    demo_lo, demo_hi = d["demo_seeds"]
    assert hi < demo_lo or lo > demo_hi
    for r in d["rows"] + d["sweep"]:
        assert [e["seed"] for e in r["records"]] == seeds, r["row"]
    text = publish.BLOCKS["transport-targets"](res)
    for name, fid, least in publish.TRANSPORT_TARGETS:
        row = next(r for r in d["rows"] if r["row"] == name and r["base_fidelity"] == fid)
        k = sum(e["success"] for e in row["records"])
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {name} at {fid} "))
        assert line.endswith("| yes |" if k / len(seeds) >= least else "| no |")
        assert f"({k} of {len(seeds)})" in line


def test_results_files_are_strict_json():
    """Results files load in strict JSON readers: no NaN or Infinity."""
    import json as _json
    from pathlib import Path as _Path

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    results = _Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    files = sorted(results.glob("*.json"))
    assert files
    for f in files:
        _json.loads(f.read_text(), parse_constant=refuse)
