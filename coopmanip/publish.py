"""``coopmanip publish``: every measured figure in the docs, written from a results file.

README.md, ``docs/*.md`` and ``benchmarks/*.md`` hold the figures the benchmarks measured in
*generated blocks*, one per table or sentence::

    <!-- generated: NAME (coopmanip publish) -->
    | a | table |
    <!-- end generated -->

or, inside a sentence, a bullet or a table cell, on one line::

    text <!-- generated: NAME (coopmanip publish) -->12.3 N<!-- end generated --> text

``coopmanip publish`` rewrites every block from the JSON files in ``benchmarks/results/``
(``bench.json``, ``rl.json``, ``formation.json``, ``locomotion.json``, ``soak.json``,
``ring_force.json``, ``transport.json``); ``coopmanip publish --check`` writes nothing, lists
each block whose text differs from what its results file gives (and blocks that are missing,
unknown or unclosed) and exits with 1 if there is any. Each block is a function of
:data:`BLOCKS`: a table from the benchmark's own table function (``coopmanip.bench``,
``coopmanip.learning.rl.format_table``), or a small template filled from the JSON. Text outside
the blocks is typed: configuration (rates, limits, tolerances, model specs), bounds and targets,
and prose without measured figures.

The internal force, everywhere it is published, is the env's ``info["internal_force"]``: the
env computes it, and its slip test, on every fifth physics step (two samples per 50 ms control
step at the default rates); :data:`FORCE_SAMPLING` says so where the figures appear.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from coopmanip.errors import ConfigError

#: the files whose generated blocks ``publish`` rewrites, relative to the repository root
DOCS = ("README.md", "docs/*.md", "benchmarks/*.md")
RESULTS = "benchmarks/results"
START = re.compile(r"<!-- generated: ([A-Za-z0-9_.-]+) \(coopmanip publish\) -->")
END = "<!-- end generated -->"
#: how the published internal force and slip test are sampled (``CoopManipEnv.step``)
FORCE_SAMPLING = ("sampled on every fifth physics step (two samples per 50 ms control step), "
                  "as the env's slip test is")


class Results:
    """The JSON files of a results folder, each read once (``results('bench')``)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self._cache: dict[str, Any] = {}

    def __call__(self, name: str) -> Any:
        if name not in self._cache:
            path = self.folder / f"{name}.json"
            if not path.is_file():
                raise ConfigError(f"results file {str(path)!r} does not exist (the benchmark "
                                  "that writes it has not been run)")
            self._cache[name] = json.loads(path.read_text())
        return self._cache[name]


Render = Callable[[Results], str]
#: block name -> the function that writes its text from the results
BLOCKS: dict[str, Render] = {}


def _block(name: str) -> Callable[[Render], Render]:
    def register(fn: Render) -> Render:
        BLOCKS[name] = fn
        return fn
    return register


def wrap(name: str, text: str) -> str:
    """``text`` between the markers of block ``name`` (block form if it spans lines)."""
    text = text.strip("\n")
    start = f"<!-- generated: {name} (coopmanip publish) -->"
    return f"{start}\n{text}\n{END}" if "\n" in text else f"{start}{text}{END}"


# ------------------------------------------------------------------------------ helpers

def _n(v: float) -> str:
    """A whole number with thin grouping as the docs write it (244 362)."""
    return f"{int(v):,}".replace(",", " ")


def _wrap_prose(text: str, width: int = 96) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False,
                                   break_long_words=False))


def _speed(res: Results, scene: str, fidelity: str,
           estimator: str = "kalman", grasp: str = "weld") -> dict[str, Any]:
    """The speed row of ``scene`` at ``fidelity`` (at ``gait``, with that trunk estimator) on
    flat ground with the box tracker and ``grasp`` (:func:`coopmanip.bench.default_speed_row`)."""
    from coopmanip.bench import default_speed_row

    row = default_speed_row(res("bench")["speed"], scene, fidelity, estimator, grasp)
    if row is None:
        raise KeyError(f"bench.json has no speed row for {scene} at {fidelity} ({estimator}, "
                       f"{grasp})")
    return row


def _quality(res: Results, script: str) -> dict[str, Any]:
    return next(q for q in res("bench")["quality"] if q["script"] == script)


def _check(q: dict[str, Any], metric: str) -> dict[str, Any]:
    """The first check of a quality row that bounds ``metric``: its ``metrics`` over its rows."""
    c = next(c for c in q["checks"] if metric in c["values"])
    return {**c["values"], **c.get("metrics", {})}


def _group(q: dict[str, Any], g: int) -> dict[str, Any]:
    return q["by_group"][str(g)]


def _clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The two-sided Clopper-Pearson interval for a rate of ``k`` in ``n``."""
    a = (1.0 - level) / 2.0

    def cdf(p: float, upto: int) -> float:  # P[X <= upto] for X ~ Bin(n, p)
        return sum(math.comb(n, i) * p**i * (1 - p)**(n - i) for i in range(upto + 1))

    def solve(f: Callable[[float], float]) -> float:  # f increasing in p, f(lo) < 0 < f(hi)
        lo, hi = 0.0, 1.0
        for _ in range(100):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
        return (lo + hi) / 2

    lower = 0.0 if k == 0 else solve(lambda p: (1 - cdf(p, k - 1)) - a)
    upper = 1.0 if k == n else solve(lambda p: a - cdf(p, k))
    return lower, upper


# ------------------------------------------------------------------------------ performance

@_block("performance")
def _performance(res: Results) -> str:
    """docs/performance.md: ``coopmanip bench``'s own page (its text and tables)."""
    from coopmanip.bench import performance_markdown

    soak_path = res.folder / "soak.json"
    return performance_markdown(res("bench"), res("soak") if soak_path.is_file() else None)


@_block("performance-summary")
def _performance_summary(res: Results) -> str:
    from coopmanip.bench import _reruns

    d = res("bench")
    g, i = _speed(res, "paper-real", "gait"), _speed(res, "paper-real", "ideal")
    gt = next((r for r in d["speed"] if r["scene"] == "paper-real" and r["fidelity"] == "gait"
               and r.get("estimator") == "ground-truth"), None)
    rough = next((r for r in d["speed"] if r["scene"] == "paper-real"
                  and r.get("terrain") == "rough"), None)
    step_ms = 1e3 / i["env_steps_per_s"]
    physics_ms = i["physics_share"] * step_ms
    rest_ms = step_ms - physics_ms - i["ik_ms_p50"]
    from coopmanip.bench import speed_target

    gait_target = speed_target("paper-real", "gait", "rtf")
    ideal_target = speed_target("paper-real", "ideal", "rtf")
    gait_ok = g["env_rtf"] >= gait_target
    options = ""
    if gt is not None:
        options += (f"; on the free joint instead of the trunk estimator at "
                    f"{gt['env_rtf']:.1f}x")
    if rough is not None:
        options += f", on rough ground at {rough['env_rtf']:.1f}x"
    ideal_ok = i["env_rtf"] >= ideal_target
    target = (f"The `ideal` target of {ideal_target:g}x is met:" if ideal_ok
              else f"The `ideal` target of {ideal_target:g}x is not met:")
    return _wrap_prose(f"""
Figures from `coopmanip bench` on this project's {d['machine']['cpus']}-core machine, which
other jobs shared (load average {d['load_start'][0]} at the start, {d['load_end'][0]} at the
end{_reruns(d)}); the full tables, with what each column means, are in
[docs/performance.md](docs/performance.md) and `benchmarks/results/bench.json`. `paper-real`
with the gait on its trunk estimator, IK, tracker and object runs at **{g['env_rtf']:.1f}x real
time** on one core (target {gait_target:g}x{'' if gait_ok else ', not met'}), next to
{g['bare_rtf']:.0f}x for bare `mj_step` on the same model{options}; at `ideal` fidelity at
**{i['env_rtf']:.1f}x** (bare
{i['bare_rtf']:.0f}x). Each figure is the median of {len(g.get('env_rtf_blocks', [])) or 1}
blocks timed beside bare physics; the gait row's blocks ranged over
{min(g.get('env_rtf_blocks', [g['env_rtf']])):.1f}-{max(g.get('env_rtf_blocks',
[g['env_rtf']])):.1f}x, and whole runs of the bench vary more than one run's blocks do, so
rows a few per cent apart are not told apart.
{target} per 50 ms control step ({step_ms:.1f} ms of wall time) the physics takes about
{physics_ms:.2f} ms and the arm IK {i['ik_ms_p50']:.2f} ms (p50), and the rest (arm servo at
every physics step, tracker, estimate, coupling, grasp wrenches, observation) about
{rest_ms:.1f} ms of Python; `python benchmarks/profile_step.py paper-real ideal` shows where
the time goes. The physics step is {1e3 / i['physics_hz']:.0f} ms ({i['physics_hz']:.0f} Hz) and
the gait updates at 100 Hz (Limits, below).""")


@_block("speed-targets")
def _speed_targets(res: Results) -> str:
    from coopmanip.bench import speed_targets, targets_table

    t = speed_targets(res("bench"), res("throughput"))
    missed = [x for x in t if x["met"] is False]
    return targets_table(t) + "\n\n" + _wrap_prose(
        f"{len(t) - len(missed)} of the {len(t)} targets are met. The second-to-last column "
        "is from the same bench row: the time left for everything but the physics at the "
        "target, against what it takes now (the physics as it is). Where that time goes: "
        "`python benchmarks/profile_step.py` and [docs/scale.md](docs/scale.md). The PPO row is "
        "bounded by the learner: its policy runs between the env steps, and its updates while "
        "the envs wait ([benchmarks/rl.md](benchmarks/rl.md)).")


@_block("speed-tables")
def _speed_tables(res: Results) -> str:
    from coopmanip.bench import speed_tables

    return speed_tables(res("bench")["speed"])


@_block("scaling-table")
def _scaling_table(res: Results) -> str:
    from coopmanip.bench import scaling_table

    return scaling_table(res("bench")["scaling"])


@_block("quality-table")
def _quality_table(res: Results) -> str:
    from coopmanip.bench import quality_table

    return quality_table(res("bench")["quality"])


@_block("peer-table")
def _peer_table(res: Results) -> str:
    from coopmanip.bench import peer_ratio_line, peer_table

    d = res("bench")
    ours = next((r for r in d.get("speed", []) if r["scene"] == "fixed-pair"), None)
    line = peer_ratio_line(d["peer"])
    return peer_table(d["peer"], ours) + (f"\n\n{_wrap_prose(line)}" if line else "")


# ------------------------------------------------------------------------------ experiments

#: what each shipped experiment does (docs/operators.md's "what" column; not a measurement)
_WHAT = {
    "fig7_roll": ("`paper-sim`, ground truth", "bimanual roll up by 24 degrees and back"),
    "fig8_yaw": ("`paper-sim`, ground truth",
                 "bimanual yaw 26 degrees left, 52 degrees right, and back"),
    "fig9_sequence": ("`paper-sim`, ground truth, free start",
                      "every mode in the paper's order, then the modes the paper skips"),
    "fig13_following": ("`paper-real`, gait, OptiTrack",
                        "group 5: the leader walks 0.75 m forward, 0.3 m left and back; the "
                        "follower follows"),
    "fig14_level_rotations": ("`paper-real`, gait, OptiTrack markers",
                              "bimanual roll, pitch and yaw references one at a time from the "
                              "level bar, each undone"),
    "fig15_rotated_rotations": ("`paper-real`, gait, OptiTrack markers",
                                "the same references from a bar yawed first"),
}
_ORDER = ("fig7_roll", "fig8_yaw", "fig9_sequence", "fig13_following", "fig14_level_rotations",
          "fig15_rotated_rotations")
#: what the paper says its Figures 14 and 15 show (its words, not a measurement)
_PAPER_14_15 = {
    "fig14_level_rotations": "each command affects the movement of the end-effector on two axes "
                             "due to the spherical trajectory",
    "fig15_rotated_rotations": "some rotation references cause a change in position in several "
                               "Cartesian axes; the displacements on each axis are larger, the "
                               "end-effectors not being level",
}


def _figures(res: Results, script: str, long: bool) -> str:
    """The "our figures" cell of one shipped experiment."""
    q = _quality(res, script)
    if script in ("fig14_level_rotations", "fig15_rotated_rotations"):
        c = _check(q, "ee_tracking_rms_mm")
        moved = "; ".join(f"{m['label']}: {', '.join(m['moved_axes']) or 'none'}"
                          for m in q["moved"])
        return (f"tracking RMS {c['ee_tracking_rms_mm']:.2f} mm, max "
                f"{c['ee_tracking_max_mm']:.2f} mm; internal force max "
                f"{c['internal_force_max_N']:.1f} N; axes the EE moved along: {moved}")
    if script in ("fig7_roll", "fig8_yaw"):
        c = _check(q, "ee_tracking_rms_mm")
        circle = _check(q, "circle_error_max_mm")["circle_error_max_mm"]
        return (f"circle error max {circle:.2f} mm; tracking RMS {c['ee_tracking_rms_mm']:.2f} mm, "
                f"max {c['ee_tracking_max_mm']:.2f} mm; internal force max "
                f"{c['internal_force_max_N']:.1f} N")
    if script == "fig9_sequence":
        g4, g5 = _group(q, 4), _check(q, "formation_pos_rms_cm")
        others = [_group(q, g)["internal_force_max_N"] for g in (2, 3, 6)]
        o = q["overall"]
        tail = ""
        if long:
            tail = ("; " + ("no slip" if not o["slips"] else f"{o['slips']} slip(s)") + ", "
                    + ("no drop" if not o["drops"] else "dropped"))
        return (("" if long else "every mode in order; ")
                + f"group 4: tracking RMS {g4['ee_tracking_rms_mm']:.2f} mm, max "
                f"{g4['ee_tracking_max_mm']:.2f} mm, internal force max "
                f"{g4['internal_force_max_N']:.1f} N; group 5: formation RMS "
                f"{g5['formation_pos_rms_cm']:.2f} cm / {g5['formation_yaw_rms_deg']:.2f} deg; "
                f"groups 2, 3, 6: internal force max "
                + " / ".join(f"{f:.0f}" for f in others) + " N" + tail)
    c = _check(q, "formation_pos_rms_cm")
    return (f"formation RMS {c['formation_pos_rms_cm']:.2f} cm / "
            f"{c['formation_yaw_rms_deg']:.2f} deg, max {c['formation_pos_max_cm']:.1f} cm, "
            "closed loop (the paper's open loop on real robots: 30-50 cm)")


_EXPERIMENTS_NOTE = ("Figures from the quality section of `coopmanip bench` "
                     "(`benchmarks/results/bench.json`), over each check's window: group 4 for "
                     "`fig7`, `fig8`, `fig14` and `fig15`, group 5 for `fig13` (all after the 3 s "
                     "settle), per mode group over the whole run for `fig9`. The internal force is "
                     + FORCE_SAMPLING + ".")


@_block("experiments")
def _experiments(res: Results) -> str:
    rows = [f"| `{s}` | {_WHAT[s][0].replace(', ground truth', '')} | "
            f"{_figures(res, s, long=False)} |" for s in _ORDER]
    return "\n".join(["| script | scene | our figures |", "|---|---|---|", *rows, "",
                      _wrap_prose(_EXPERIMENTS_NOTE)])


@_block("experiments-operators")
def _experiments_operators(res: Results) -> str:
    rows = [f"| `{s}` | {_WHAT[s][0]} | {_WHAT[s][1]} | {_figures(res, s, long=True)} |"
            for s in _ORDER]
    return "\n".join(["| script | scene | what | our figures |", "|---|---|---|---|", *rows, "",
                      _wrap_prose(_EXPERIMENTS_NOTE)])


@_block("fig14-15")
def _fig14_15(res: Results) -> str:
    from coopmanip.experiments.metrics import MOVED_M

    rows = []
    for script in ("fig14_level_rotations", "fig15_rotated_rotations"):
        q = _quality(res, script)
        for k, m in enumerate(q["moved"]):
            x, y, z = (1e3 * v for v in m["moved_m"])
            rows.append(f"| {f'`{script}`' if k == 0 else ''} | "
                        f"{_PAPER_14_15[script] if k == 0 else ''} | {m['label']} "
                        f"({', '.join(m['axes'])}) | {x:.0f} / {y:.0f} / {z:.0f} | "
                        f"{', '.join(m['moved_axes']) or 'none'} |")
    return "\n".join([
        "| script | the paper's figure shows | reference | ours: EE r1 moved x / y / z [mm] "
        "| ours: axes moved |", "|---|---|---|---|---|", *rows, "",
        _wrap_prose(f"An axis counts as moved when the EE went further than "
                    f"{1e3 * MOVED_M:.0f} mm along it during the reference (the largest change "
                    "from where it was when the reference began; ground truth, `coopmanip "
                    "bench`'s quality section).")])


@_block("experiments-wall")
def _experiments_wall(res: Results) -> str:
    d = res("bench")
    run = (d.get("section_runs") or {}).get("quality", d)
    text = _wrap_prose(f"""
The quality section replays each script as `coopmanip replay NAME` does, without plots (the
checks of `fig7`, `fig8` and `fig13` skip the first 3 s after reset, while the grasps settle).
Simulated and wall time of those replays on the project's {run['machine']['cpus']}-core
machine, shared with other jobs (load average {run['load_start'][0]} at the start,
{run['load_end'][0]} at the end), in the run of {run['started'][:10]}:""")
    rows = [f"| `{s}` | {_quality(res, s)['simulated_s']:.0f} s | "
            f"{_quality(res, s)['wall_s']:.1f} s |" for s in _ORDER]
    return "\n".join([text, "", "| script | simulated | wall |", "|---|---|---|", *rows])


@_block("fig9-groups")
def _fig9_groups(res: Results) -> str:
    q = _quality(res, "fig9_sequence")
    f = [_group(q, g)["internal_force_max_N"] for g in (2, 3, 6)]
    track = max(_group(q, g)["ee_tracking_max_mm"] for g in (2, 3, 6))
    slips = sum(_group(q, g)["slips"] for g in (2, 3, 6))
    held = "no grasp slipped" if not slips else f"{slips} grasp(s) slipped"
    return (f"in `fig9_sequence`, modes that move a base while both arms hold the object (groups "
            f"2, 3 and 6) raise the internal force to {f[0]:.0f}, {f[1]:.0f} and {f[2]:.0f} N at "
            f"most (group 4: {_group(q, 4)['internal_force_max_N']:.0f} N). Their EE tracking "
            f"stays within {track:.1f} mm, and {held} at the script's 0.03 m/s base speed.")


@_block("fig13-shake")
def _fig13_shake(res: Results) -> str:
    q = _quality(res, "fig13_following")
    o = q["overall"]
    # group 4's bounds, as the shipped scripts state them
    lim = next(c["max"] for c in _quality(res, "fig7_roll")["checks"]
               if "ee_tracking_rms_mm" in c["max"])
    over = [name for name, key in (("the RMS", "ee_tracking_rms_mm"),
                                   ("the max", "ee_tracking_max_mm"),
                                   ("the force", "internal_force_max_N")) if o[key] > lim[key]]
    listed = over[0] if len(over) == 1 else ", ".join(over[:-1]) + " and " + over[-1]
    verdict = ("all within group 4's bounds" if not over else
               f"{listed} {'is' if len(over) == 1 else 'are'} over group 4's bounds "
               f"({lim['ee_tracking_rms_mm']:g} mm RMS, "
               f"{lim['ee_tracking_max_mm']:g} mm max, {lim['internal_force_max_N']:g} N)")
    return (f"in `fig13_following`, the walking bases shake the arms. The EE tracking error is "
            f"{o['ee_tracking_rms_mm']:.1f} mm RMS and {o['ee_tracking_max_mm']:.1f} mm at most, "
            f"and the internal force reaches {o['internal_force_max_N']:.0f} N: {verdict}.")


# ------------------------------------------------------------------------------ formation

@_block("formation-loss")
def _formation_loss(res: Results) -> str:
    f = res("formation")
    loss, walk = f["loss_0.5s_gait"], f["group5_gait"]
    return (f"A 0.5 s loss of the walking follower in group 5 peaks at "
            f"{100 * loss['true_pos_max_m']:.1f} cm of formation error (`benchmarks/formation.py`,"
            f" which also measures the group-5 walk: {100 * walk['true_pos_rms_m']:.1f} cm RMS, "
            f"{100 * walk['true_pos_max_m']:.1f} cm max at `gait` with OptiTrack, from ground "
            "truth).")


@_block("formation-loss-estimate")
def _formation_loss_estimate(res: Results) -> str:
    loss = res("formation")["loss_0.5s_gait"]
    return (f"the follower's formation error peaks at "
            f"{100 * loss['true_pos_max_m']:.1f} cm (its estimate's at "
            f"{100 * loss['est_pos_max_m']:.1f} cm), `benchmarks/formation.py`")


# ------------------------------------------------------------------------------ limits

@_block("ring-force")
def _ring_force(res: Results) -> str:
    d = res("ring_force")
    rows = d["rows"]
    words = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
    parts = ", ".join(f"{words.get(r['robots'], r['robots'])} robots "
                      f"{r['internal_force_first_step_N']:.0f} / {r['internal_force_max_N']:.0f} N"
                      for r in rows)
    slipped = [r for r in rows if r["slips"]]
    limit = rows[0]["force_limit_N"]
    if slipped:
        def lost(r: dict[str, Any]) -> str:
            k = len(r["slips"])
            return (f"{words.get(r['robots'], r['robots'])} robots lost "
                    + ("a grasp" if k == 1 else f"{k} grasps, the first") +
                    f" at {r['first_slip_s']:.2f} s")

        slip = f"; at the default {limit:.0f} N limit " + ", ".join(lost(r) for r in slipped)
    else:
        slip = f"; no grasp slipped at the default {limit:.0f} N limit"
    return (f"in the grasped start, holding still (`ideal`, {d['seconds']:.0f} s, "
            "`benchmarks/ring_force.py`), the internal force at "
            f"the first control step / its largest value are {parts}{slip}.")


@_block("locomotion-random")
def _locomotion_random(res: Results) -> str:
    d = res("locomotion")
    a, b = d["a1"]["random"], d["aliengo"]["random"]
    same = a["episodes"] == b["episodes"] and a["seconds"] == b["seconds"]
    if same:
        return (f"{a['falls'] + b['falls']} falls in {a['episodes']} random "
                f"{a['seconds']:.0f} s episodes each for the A1 and the Aliengo")
    return (f"A1: {a['falls']} falls in {a['episodes']} random {a['seconds']:.0f} s episodes; "
            f"Aliengo: {b['falls']} in {b['episodes']} of {b['seconds']:.0f} s")


@_block("estimator")
def _estimator(res: Results) -> str:
    d = res("locomotion")
    rows = []
    for base, arm in (("a1", "coop6"), ("aliengo", "vx300s")):
        for est, label in (("kalman", "Kalman + tracker (default)"),
                           ("kalman-no-tracker", "Kalman, no tracker")):
            e = d[base]["estimators"][est]
            tr = e["tracking"]
            rr = e.get("random")
            ee = (rr or tr)["estimate_error"]
            falls = f"{rr['falls']} / {rr['episodes']}" if rr else "-"
            us = f"{rr['estimator_us_p50']:.0f}" if rr else "-"
            rows.append(
                f"| {base} + {arm} | {label} | {tr['lin_rms']:.4f} / {tr['yaw_rms']:.4f} | "
                f"{falls} | {ee['velocity_m_s']['rms']:.3f} | "
                f"{100 * ee['height_m']['rms']:.2f} | {ee['tilt_deg']['rms']:.2f} | "
                f"{ee['heading_deg']['rms']:.2f} | {us} |")
    a = d["a1"]
    head = ("| robot | estimator | tracking RMS lin / yaw [m/s, rad/s] | falls in random "
            f"{a['random']['seconds']:.0f} s episodes | velocity error RMS [m/s] | height error "
            "RMS [cm] | tilt error RMS [deg] | heading error RMS [deg] | estimator per update "
            "p50 [us] |\n|---|---|---|---|---|---|---|---|---|")
    gt = ("With the free joint (`ground-truth`) the same tracking is "
          f"{a['tracking']['lin_rms']:.4f} / {a['tracking']['yaw_rms']:.4f} (A1) and "
          f"{d['aliengo']['tracking']['lin_rms']:.4f} / "
          f"{d['aliengo']['tracking']['yaw_rms']:.4f} (Aliengo); the targets are 0.03 m/s "
          "and 0.05 rad/s, and 0 falls.")
    return head + "\n" + "\n".join(rows) + "\n\n" + gt


@_block("terrain")
def _terrain(res: Results) -> str:
    from coopmanip.bench import terrain_table

    d = res("terrain")
    lines = [terrain_table(d)]
    target = 100 * d["target_formation_rms_m"]
    return "\n".join(lines) + (f"\n\nTargets: 0 falls, no drop, formation RMS <= {target:.0f} "
                               "cm. Climbed: the highest a trunk rose above its start.")


@_block("grasp")
def _grasp(res: Results) -> str:
    from coopmanip.bench import grasp_tables

    d = res("grasp")
    return grasp_tables(d) + (
        f"\n\nTargets (contact): at most {d['target_in_hand_shift_mm']:g} mm and "
        f"{d['target_in_hand_turn_deg']:g} deg in the hands during the roll and the yaw, every "
        "replay check passed; a pull past the pads' friction slides the object out (a slip).")


@_block("grasp-cost")
def _grasp_cost(res: Results) -> str:
    parts = []
    # paper-sim has no legged base: its rows are at fidelity 'any'
    for scene, fidelity in (("paper-real", "gait"), ("paper-sim", "any")):
        w = _speed(res, scene, fidelity)["env_rtf"]
        c = _speed(res, scene, fidelity, grasp="contact")["env_rtf"]
        how = (f"{100 * (1 - c / w):.0f}% slower" if c <= w
               else f"{100 * (c / w - 1):.0f}% faster")
        parts.append(f"`{scene}` runs at {c:.1f}x real time with the contact grasp "
                     f"against {w:.1f}x with the weld ({how})")
    return "; ".join(parts) + " (`coopmanip bench`)"


@_block("markers")
def _markers(res: Results) -> str:
    from coopmanip.bench import markers_table

    return markers_table(res("markers")) + (
        "\n\nFrames with a pose: three or more of the body's markers triangulated. The errors "
        "are the fitted pose against the simulator's at the frame's time.")


@_block("markers-cost")
def _markers_cost(res: Results) -> str:
    c = res("markers")["cost"]
    box, mk = c["rtf"]["optitrack"], c["rtf"]["optitrack-markers"]
    ms = c["tracker_ms_per_step"]
    return (f"on `{c['scene']}` at `{c['fidelity']}` the marker tracker runs at {mk:.1f}x "
            f"real time against {box:.1f}x with the box tracker, stepped in alternating blocks "
            f"in one run beside bare `mj_step` at {c['bare_rtf']:.0f}x "
            f"({100 * c['markers_over_box']:.0f}% of the box tracker's rate; the tracker takes "
            f"{ms['optitrack-markers']:.2f} ms of each 50 ms control step against "
            f"{ms['optitrack']:.2f} ms): " + ("under" if mk < 8.0 else "within")
            + " the 8x target (`benchmarks/markers.py`). The machine's speed drifts between "
            "runs, the ratio less")


#: what each profiled piece is and where it runs (docs/scale.md's table; a description, not a
#: measurement)
_SCALE_WHERE = {
    "mj_step": "MuJoCo (C): the physics, every physics step",
    "team.before_substep": "Python: per physics step, the base drivers and the arm servo",
    "LeggedDriver.apply": "Python: per physics step and legged base, its gait and estimator",
    "LeggedController.compute": "Python (plain floats): the gait's stance QP and torques",
    "TrunkEstimator.update": "Python (plain floats): the trunk's IMU, legs and Kalman filter",
    "ArmServo.apply": "numpy: the arm servo's set-points",
    "team.after_substep": "Python: per physics step, the tracker and the grasp checks",
    "team.command": "Python: per control step, modes, coupling, IK and the checks",
    "ArmIK.solve": "mink + daqp (a QP per iteration, C): the arms' IK",
    "couple": "numpy: the mode's coupling (targets for every arm and base)",
    "team.estimate": "Python: per control step, the team's estimated state",
    "team.status": "Python: per control step, grasps, forces, falls",
}
#: the pieces docs/scale.md's profile lists, in order (the others are inside them or small)
_SCALE_PIECES = ("mj_step", "team.command", "ArmIK.solve", "couple", "team.before_substep",
                 "LeggedDriver.apply", "LeggedController.compute", "TrunkEstimator.update",
                 "ArmServo.apply", "team.after_substep", "team.estimate", "team.status")


@_block("scale-profile")
def _scale_profile(res: Results) -> str:
    from coopmanip.bench import table

    prof = res("profile_step")
    where = _SCALE_WHERE
    cases = prof["cases"]
    head = ["piece", "where it runs"] + [f"`{c['preset']}` {c['fidelity']} [ms]" for c in cases]
    rows = []
    for piece in _SCALE_PIECES:
        if not any(piece in c["pieces_s"] for c in cases):
            continue
        rows.append([f"`{piece}`", where.get(piece, "Python")] + [
            f"{1e3 * c['pieces_s'][piece]:.2f}" if piece in c["pieces_s"] else "-"
            for c in cases])
    rows.append(["whole control step", ""] + [f"{1e3 * c['step_s']:.2f}" for c in cases])
    return table(head, rows) + (
        "\n\nMilliseconds per 50 ms control step (`benchmarks/results/profile_step.json`). "
        "`LeggedDriver.apply` (the gait and the estimator of each legged base) runs inside "
        "`team.before_substep`, and `ArmIK.solve` and `couple` inside `team.command`.")


@_block("scale-bound")
def _scale_bound(res: Results) -> str:
    from coopmanip.bench import table

    rows = []
    for c in res("profile_step")["cases"]:
        step, dt = c["step_s"], c["control_dt"]
        phys = c["pieces_s"].get("mj_step", 0.0)
        rest = step - phys
        rows.append([f"`{c['preset']}` {c['fidelity']}", f"{dt / step:.1f}",
                     f"{c['bare_rtf']:.0f}", f"{100 * phys / step:.0f}%",
                     f"{1e3 * rest:.2f}", f"{dt / rest:.1f}"])
    return table(["team", "env real-time factor (timers on)", "bare mj_step real-time factor",
                  "physics' share of the step", "controllers per control step [ms]",
                  "controllers' own bound (physics free) [x real time]"], rows) + (
        "\n\nThe last column is what one core could reach per env if the physics cost "
        "nothing: the controllers alone, as they run today, allow no more. A batched port "
        "therefore has to move the controllers onto the accelerator with the physics; then "
        "the bound is the accelerator's throughput of both, which only a port can measure.")


@_block("ray-scaling")
def _ray_scaling(res: Results) -> str:
    from coopmanip.bench import ray_scaling_table

    r = res("ray_scaling")
    w = r["worker"]
    two = next(x for x in r["runs"] if x["workers"] == 2)
    one = next(x for x in r["runs"] if x["workers"] == 1)
    return (ray_scaling_table(r) + "\n\n"
            f"{r['episodes']} episodes of `coopmanip eval {r['operator']} --task {r['task']}` at "
            f"`{r['base_fidelity']}` ({r['simulated_s']:.0f} s simulated), on a local Ray "
            f"instance of 2 CPUs (`benchmarks/ray_scaling.py`, each way twice in alternating "
            f"order, the mean). 2 workers run {two['episodes_per_s'] / one['episodes_per_s']:.2f}"
            f"x as many episodes per second as 1. A worker costs {w['start_s']:.1f} s to start "
            f"(its env and operator made) and {w['rss_mb']:.0f} MB of memory.")


@_block("soak-force-limit")
def _soak_force_limit(res: Results) -> str:
    runs = [r for r in res("soak")["runs"] if r]
    ended = sum(r["episodes"] - r["truncated"] for r in runs)
    force = sum(r["terminations"]["force limit"] for r in runs)
    return (f"in the soak (`benchmarks/soak.py`) {_n(force)} of the {_n(ended)} random-command "
            "episodes that ended before their time limit ended this way")


# ------------------------------------------------------------------------------ RL

_PPO, _LINEAR = "ppo (trained on ideal)", "linear (untrained)"
#: the RL tables' rows, in order; a section lists those it has (the 2 ms evaluation has no
#: ``linear`` rows: the untrained linear rule was added on the 5 ms step)
_RL_ORDER = ((_PPO, "ideal"), (_PPO, "gait"), (_LINEAR, "ideal"), (_LINEAR, "gait"),
             ("scripted", "ideal"), ("scripted", "gait"), ("random", "ideal"), ("random", "gait"))


def _rl_rows(section: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(r["row"], r["base_fidelity"]): r for r in section["results"]}


def _rl_table(section: dict[str, Any]) -> str:
    from coopmanip.learning.rl import EpisodeRecord, EvalResult, format_table

    by = {(r["row"], r["base_fidelity"]): r for r in section["results"]}
    results = []
    for key in (k for k in _RL_ORDER if k in by):
        r = by[key]
        recs = tuple(EpisodeRecord(**e) for e in section["records"][f"{key[0]} on {key[1]}"])
        results.append(EvalResult(r["row"], r["task"], r["base_fidelity"], recs))
    return format_table(results)


def _reeval(res: Results) -> dict[str, Any]:
    rl = res("rl")
    if "reevaluation" not in rl:
        raise ConfigError("rl.json has no 'reevaluation'; run python benchmarks/rl.py --phase "
                          "reevaluate")
    return rl["reevaluation"]


def _same_success(res: Results) -> str:
    old, new = _rl_rows(res("rl")), _rl_rows(_reeval(res))
    both = [k for k in _RL_ORDER if k in old and k in new]
    changed = [f"{k[0].split(' ')[0]} on {k[1]} {100 * old[k]['success_rate']:.0f}% -> "
               f"{100 * new[k]['success_rate']:.0f}%"
               for k in both if old[k]["success_rate"] != new[k]["success_rate"]]
    every = ("every row" if len(both) == len(new) else "every row that ran on it")
    return (f"with the same success as on the 2 ms step in {every}" if not changed else
            "success changed from the 2 ms step: " + "; ".join(changed))


def _k_of(r: dict[str, Any]) -> str:
    return f"{round(r['success_rate'] * r['episodes'])} of {r['episodes']}"


def _fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """The two-sided p-value of Fisher's exact test that rates ``k1 / n1`` and ``k2 / n2`` are
    one rate (tables at most as likely as the observed one, margins fixed)."""
    total, k = n1 + n2, k1 + k2

    def prob(a: int) -> float:
        return math.comb(n1, a) * math.comb(n2, k - a) / math.comb(total, k)

    seen = prob(k1)
    return min(1.0, sum(p for a in range(max(0, k - n2), min(k, n1) + 1)
                        if (p := prob(a)) <= seen * (1 + 1e-9)))


def _linear_verdict(res: Results) -> dict[str, Any] | None:
    """The untrained linear rule against PPO in the re-evaluation, per base (``None``: no
    linear rows): the successes of each, the largest gap in episodes and the smallest p-value
    of Fisher's exact test over the bases."""
    new = _rl_rows(_reeval(res))
    fids = [f for f in ("ideal", "gait") if (_LINEAR, f) in new and (_PPO, f) in new]
    if not fids:
        return None

    def k(r: dict[str, Any]) -> int:
        return round(r["success_rate"] * r["episodes"])

    gaps = {f: k(new[(_PPO, f)]) - k(new[(_LINEAR, f)]) for f in fids}
    ps = {f: _fisher_exact(k(new[(_LINEAR, f)]), new[(_LINEAR, f)]["episodes"],
                           k(new[(_PPO, f)]), new[(_PPO, f)]["episodes"]) for f in fids}
    return {"fids": fids, "gap": max(abs(g) for g in gaps.values()), "gaps": gaps,
            "p": min(ps.values()), "chance": min(ps.values()) >= 0.05}


def _episodes(n: int) -> str:
    return "one episode" if n == 1 else f"{n} episodes"


def _linear_rows_note(res: Results) -> str:
    if _linear_verdict(res) is None:
        return ""
    return (" The `linear (untrained)` rows (`coopmanip eval linear --task carry`, added on this "
            "step) are a fixed linear rule with no learning that sees and sends what PPO does "
            "(below).")


@_block("rl-reevaluation")
def _rl_reevaluation(res: Results) -> str:
    return _rl_table(_reeval(res))


@_block("rl-reevaluation-intro")
def _rl_reevaluation_intro(res: Results) -> str:
    rl, re_ = res("rl"), _reeval(res)
    s = rl["train"]["settings"]
    return _wrap_prose(f"""
PPO on `Carry-v0`, `{s['base_fidelity']}` bases, {s['n_envs']} envs, {s['max_minutes']:.0f}
minutes on this 2-core machine, evaluated on {re_['episodes_per_row']} episodes per row with the
same goals ([benchmarks/rl.md](benchmarks/rl.md)); the policy never saw the `gait` bases. It was
trained on the 2 ms physics step; the table is its re-evaluation on the current
{1e3 * re_['physics']['timestep_s']:.0f} ms step (`python benchmarks/rl.py --phase reevaluate`:
the same model and seeds, not retrained), {_same_success(res)}.{_linear_rows_note(res)} The peak
internal force is each episode's largest, {FORCE_SAMPLING}:""")


@_block("rl-reevaluation-bench")
def _rl_reevaluation_bench(res: Results) -> str:
    re_ = _reeval(res)
    return _wrap_prose(f"""
The model above was trained and evaluated when the physics step was 2 ms. The physics step is
now {1e3 * re_['physics']['timestep_s']:.0f} ms and the gait updates at
{re_['physics']['gait_hz']:.0f} Hz. The same saved model, re-evaluated without retraining on the
same {re_['episodes_per_row']} goals per row by `python benchmarks/rl.py --phase reevaluate`
(each row is `coopmanip eval results/rl_carry_ppo.zip --episodes {re_['episodes_per_row']}
[--base-fidelity gait]`, and the baselines likewise; one process), {_same_success(res)}.
{_linear_rows_note(res)} The rows are in `results/rl.json` under `reevaluation`, every episode
included:""")


@_block("rl-linear")
def _rl_linear(res: Results) -> str:
    """What the untrained linear rule's rows say about what PPO learned on Carry."""
    from coopmanip.policies.baselines import LinearCarry

    v = _linear_verdict(res)
    if v is None:
        raise ConfigError("rl.json's reevaluation has no 'linear (untrained)' rows; run python "
                          "benchmarks/rl.py --phase reevaluate")
    re_ = _reeval(res)
    new = _rl_rows(re_)
    li, lg, pi, pg = (new[(_LINEAR, "ideal")], new[(_LINEAR, "gait")], new[(_PPO, "ideal")],
                      new[(_PPO, "gait")])
    gx, gy, gw = (f"{g:g}" for g in LinearCarry.GAINS)

    def ttg(r: dict[str, Any]) -> str:
        t = r["time_to_goal_s"]
        return "-" if t is None else f"{t:.1f} s"

    if v["gap"] == 0:
        same = "It matches PPO's success on every base"
    else:
        same = (f"Its success is within {_episodes(v['gap'])} of PPO's on every base, "
                + ("a gap that a two-sided Fisher exact test does not tell from chance"
                   if v["chance"] else "a gap that a two-sided Fisher exact test calls real")
                + f" (p = {v['p']:.2f})")
    if v["chance"]:
        meaning = (f"{same}, so Carry's success rate does not show what learning adds: with the "
                   "hand-designed `object` action and the goal-relative observation, a rule with "
                   "three hand-set gains succeeds as often"
                   + ("." if v["gap"] == 0 else
                      f" as {li['episodes']} episodes per base can tell."))
    else:
        meaning = f"{same}: on Carry, the trained policy succeeds more often than the rule."
    fails = [f"seed {e['seed']} on `{f}` (" + (f"{e['termination'].split(': ')[-1]} at "
                                                 f"{e['time_s']:.1f} s" if e["termination"]
                                                 else "the time limit") + ")"
             for f in ("ideal", "gait")
             for e in re_["records"][f"{_LINEAR} on {f}"] if not e["success"]]
    peaks = (f"its largest peak internal force, {li['peak_force_max_N']:.0f} N on `ideal` and "
             f"{lg['peak_force_max_N']:.0f} N on `gait` against PPO's "
             f"{pi['peak_force_max_N']:.0f} and {pg['peak_force_max_N']:.0f} N")
    what = ("its one failure" if len(fails) == 1 else f"its {len(fails)} failures")
    force = (f" Where they differ: {what}, {', '.join(fails)}, and {peaks}." if fails else
             f" The rule never fails; where they differ is {peaks}.")
    return _wrap_prose(f"""
**What the comparison shows:** the untrained linear rule (`LinearCarry`: `clip({gx} dx, {gy} dy,
{gw} dyaw)` of the goal offset in PPO's own observation, sent as PPO's own `object` action; no
training) reaches the goal in {_k_of(li)} episodes on `ideal` and {_k_of(lg)} on `gait`, where
PPO reaches it in {_k_of(pi)} and {_k_of(pg)}, with a time to goal of {ttg(li)} and {ttg(lg)}
(PPO's {ttg(pi)} and {ttg(pg)}). {meaning}{force}""")


@_block("rl-results")
def _rl_results(res: Results) -> str:
    return _rl_table(res("rl"))


@_block("rl-headline")
def _rl_headline(res: Results) -> str:
    old, new = _rl_rows(res("rl")), _rl_rows(_reeval(res))
    p = "ppo (trained on ideal)"

    def k_of(r: dict[str, Any]) -> str:
        return f"{round(r['success_rate'] * r['episodes'])} of {r['episodes']}"

    pi, pg = old[(p, "ideal")], old[(p, "gait")]
    si, sg = old[("scripted", "ideal")], old[("scripted", "gait")]
    ri, rg = old[("random", "ideal")], old[("random", "gait")]
    faster = sorted([pi["time_to_goal_s"] - si["time_to_goal_s"],
                     pg["time_to_goal_s"] - sg["time_to_goal_s"]])
    lo, hi = f"{faster[0]:.1f}", f"{faster[1]:.1f}"
    span = lo if lo == hi else f"{lo}-{hi}"
    speed = (f"is {span} s faster to the goal" if faster[0] > 0 else
             f"differs in time to goal by {faster[0]:+.1f} to {faster[1]:+.1f} s")
    rand = ("never succeeds" if ri["success_rate"] == 0 and rg["success_rate"] == 0 else
            f"succeeds in {100 * ri['success_rate']:.0f}% (ideal) and "
            f"{100 * rg['success_rate']:.0f}% (gait)")
    return _wrap_prose(f"""
**Result: the PPO policy reached the goal in {k_of(pi)} episodes
({100 * pi['success_rate']:.0f}%, target >= 80%) on the `ideal` bases it was trained on, and in
{k_of(pg)} on the walking `gait` bases it never saw.** The scripted baseline succeeds in
{100 * si['success_rate']:.0f}% (ideal) and {100 * sg['success_rate']:.0f}% (gait) of episodes
and {speed}; a random policy {rand}. Re-evaluated on the current
{1e3 * _reeval(res)['physics']['timestep_s']:.0f} ms physics step (the last section), the policy
reaches the goal in {k_of(new[(p, 'ideal')])} (ideal) and {k_of(new[(p, 'gait')])} (gait).
{_headline_linear(res)}""")


def _headline_linear(res: Results) -> str:
    v = _linear_verdict(res)
    if v is None:
        return ""
    new = _rl_rows(_reeval(res))
    li, lg = new[(_LINEAR, "ideal")], new[(_LINEAR, "gait")]
    head = (f"An untrained linear rule on PPO's own observation and action reaches it in "
            f"{_k_of(li)} (ideal) and {_k_of(lg)} (gait) there")
    if v["gap"] == 0:
        return f"{head}, as PPO does: Carry's success rate does not show what learning adds."
    if v["chance"]:
        return (f"{head}, a gap from PPO that a Fisher exact test does not tell from chance "
                f"(p = {v['p']:.2f}): Carry's success rate does not show what learning adds.")
    return f"{head}: PPO succeeds more often (Fisher exact test, p = {v['p']:.2f})."


@_block("rl-eval-minutes")
def _rl_eval_minutes(res: Results) -> str:
    rl = res("rl")
    total = sum(r["wall_s"] for r in rl["results"])
    return (f"about {rl['train']['wall_s'] / 60:.0f} min of training, then about "
            f"{total / 2 / 60:.0f} min of evaluation on 2 cores")


@_block("rl-transfer")
def _rl_transfer(res: Results) -> str:
    old = _rl_rows(res("rl"))
    p = "ppo (trained on ideal)"
    pi, pg = old[(p, "ideal")], old[(p, "gait")]
    si, sg = old[("scripted", "ideal")], old[("scripted", "gait")]
    rg = old[("random", "gait")]
    same = pi["success_rate"] == pg["success_rate"]
    keeps = (f"it keeps its {100 * pi['success_rate']:.0f}% success" if same else
             f"its success goes from {100 * pi['success_rate']:.0f}% to "
             f"{100 * pg['success_rate']:.0f}%")
    dt = pg["time_to_goal_s"] - pi["time_to_goal_s"]
    bad = [k for k in (p, "scripted") for f in ("ideal", "gait")
           if old[(k, f)]["falls"] or old[(k, f)]["outcomes"].get("force limit")]
    harm = ("No episode of either fell or tripped the grasps' force limit." if not bad else
            "Some of their episodes fell or tripped the grasps' force limit (table).")
    return _wrap_prose(f"""
Sim-to-sim transfer: the policy never saw the `gait` bases in training. On them {keeps}, and its
time to goal changes by {dt:+.1f} s. The gait raises the internal force (mean peak
{pi['peak_force_mean_N']:.0f} -> {pg['peak_force_mean_N']:.0f} N, largest
{pi['peak_force_max_N']:.0f} -> {pg['peak_force_max_N']:.0f} N); for the scripted baseline
{si['peak_force_mean_N']:.0f} -> {sg['peak_force_mean_N']:.0f} N and
{si['peak_force_max_N']:.0f} -> {sg['peak_force_max_N']:.0f} N. {harm} A random policy on the
gait bases falls in {rg['falls']} of {rg['episodes']} episodes: the same commands, sent without
purpose, are not safe.""")


def _rolling_success(curve: dict[str, Any], upto: int, n: int = 100) -> tuple[float, int]:
    """Training success over the last ``n`` episodes that ended by step ``upto``, and how many."""
    idx = [k for k, s in enumerate(curve["timesteps"]) if s <= upto][-n:]
    if not idx:
        return math.nan, 0
    return sum(curve["success"][k] for k in idx) / len(idx), len(idx)


@_block("rl-curve")
def _rl_curve(res: Results) -> str:
    rl = res("rl")
    curve = rl["curve"]
    lines = ["| env steps | wall time [min] | training success (last 100 episodes) | "
             "periodic eval (10 episodes) | eval time to goal [s] |", "|---|---|---|---|---|"]
    for e in rl["periodic_evals"]:
        ok, n = _rolling_success(curve, e["timesteps"])
        train = "-" if not n else (f"{100 * ok:.0f}%" + ("" if n == 100 else f" ({n} episodes)"))
        lines.append(f"| {_n(e['timesteps'])} | {e['wall_s'] / 60:.1f} | {train} | "
                     f"{100 * e['success_rate']:.0f}% | {e['time_to_goal_s']:.1f} |")
    return "\n".join(lines)


@_block("rl-throughput")
def _rl_throughput(res: Results) -> str:
    t = res("throughput")
    before, after = t["env_rate_before"]["steps_per_s"], t["env_rate_after"]["steps_per_s"]
    ratio = t["ppo_over_env"]
    verdict = "meets" if ratio >= t["target"] else "misses"
    overlap = t["eval_overlap_s"]
    return _wrap_prose(
            f"PPO on Carry at `{t['base_fidelity']}` with {t['n_envs']} envs trained for "
            f"{t['ppo_learn_wall_s'] / 60:.0f} minutes at {t['ppo_learn_steps_per_s']:.0f} env "
            f"steps per second ({_n(t['ppo_timesteps'])} steps), against the envs' own "
            f"{t['env_steps_per_s']:.0f} steps per second (the same two env processes stepped "
            f"with random actions, {before:.0f} before the training and {after:.0f} after): "
            f"{100 * ratio:.0f}%, which {verdict} the {100 * t['target']:.0f}% target "
            f"(`benchmarks/throughput.py`). Its {t['evaluations']} periodic evaluations ran "
            f"in a process of their own while the training went on (each took "
            f"{min(overlap):.0f} to {max(overlap):.0f} s from start to end), at CPU priority "
            f"nice {t['eval_nice']}. The gap to the envs' own rate is the learner's share of the "
            "two cores: its policy runs between the env steps, its updates while the envs wait."
            + _learner_line(t["learner"]))


def _learner_line(p: dict[str, Any]) -> str:
    """The learner's own cost, from ``throughput.json``'s ``learner``."""
    c = p["cpu_ms_per_vec_step"]
    return (f" Timed piece by piece in a short run of its own ({p['rollouts']} rollouts), the "
            f"learner spends, per step of both envs, {c['forward']:.2f} ms of CPU on the policy, "
            f"{c['rest of the collection']:.2f} ms on the rest of stable-baselines3's "
            f"collection and {c['update']:.2f} ms (amortised) on the updates, all while the "
            f"envs wait, and {c['send'] + c['receive']:.2f} ms in the pipes to them; the envs' "
            f"own step of both takes {p['env_ms_per_vec_step']:.2f} ms, so training can keep at "
            f"most {100 * p['bound']:.0f}% of their rate on this machine.")


@_block("rl-training")
def _rl_training(res: Results) -> str:
    rl = res("rl")
    t, evals, s = rl["train"], rl["periodic_evals"], rl["train"]["settings"]
    best = max(e["success_rate"] for e in evals)
    first = next(k for k, e in enumerate(evals)
                 if all(x["success_rate"] == best for x in evals[k:]))
    e0, e1 = evals[first], evals[-1]
    return _wrap_prose(f"""
Training: {_n(t['timesteps'])} env steps in {t['wall_s'] / 60:.1f} min, or
{t['steps_per_s']:.1f} steps/s with {s['n_envs']} envs. That includes the periodic evaluations,
which run in the main process while the {s['n_envs']} env workers wait. There were
{_n(len(rl['curve']['timesteps']))} training episodes. The periodic evaluation reached
{100 * best:.0f}% at {_n(e0['timesteps'])} steps ({e0['wall_s'] / 60:.0f} min) and stayed there;
after that the time to goal on the evaluation seeds went from {e0['time_to_goal_s']:.1f} s to
{e1['time_to_goal_s']:.1f} s.""")


@_block("rl-first-eval")
def _rl_first_eval(res: Results) -> str:
    e = res("rl")["periodic_evals"][0]
    return (f"at {_n(e['timesteps'])} steps it succeeded in "
            f"{round(e['success_rate'] * e['episodes'])} of {e['episodes']} episodes.")


@_block("rl-interval")
def _rl_interval(res: Results) -> str:
    r = _rl_rows(res("rl"))[("ppo (trained on ideal)", "ideal")]
    k = round(r["success_rate"] * r["episodes"])
    lo, hi = _clopper_pearson(k, r["episodes"])
    return (f"The {100 * r['success_rate']:.0f}% is {k} of {r['episodes']} episodes: the "
            f"two-sided 95% Clopper-Pearson interval for the true rate is "
            f"{100 * lo:.1f}-{100 * hi:.1f}%.")


@_block("rl-model-size")
def _rl_model_size(res: Results) -> str:
    size = (res.folder / "rl_carry_ppo.zip").stat().st_size
    return f"{size / 1000:.0f} kB"


@_block("rl-env-speed")
def _rl_env_speed(res: Results) -> str:
    i = _speed(res, "paper-real", "ideal")
    return (f"`coopmanip bench` measures {i['env_steps_per_s']:.0f} env steps/s in one process "
            f"(`paper-real`, `ideal`, on the current {1e3 / i['physics_hz']:.0f} ms physics "
            "step; training ran on the 2 ms one, with more physics steps per control step)")


# ------------------------------------------------------------------------------ transport

#: the targets the Transport benchmark is held to: (row, base, least success)
TRANSPORT_TARGETS = (("scripted", "ideal", 0.95), ("scripted", "gait", 0.90),
                     ("bc-200", "ideal", 0.80), ("bc-200", "gait", 0.60))
#: the most points of success the learned operator may lose in the tracker sweep
TRANSPORT_SWEEP_COST = 5.0


def _transport_rows(res: Results) -> list[dict[str, Any]]:
    return list(res("transport")["rows"])


def _transport_result(r: dict[str, Any]) -> Any:
    from coopmanip.learning.rl import EpisodeRecord, EvalResult

    return EvalResult(r["row"], r["task"], r["base_fidelity"],
                      tuple(EpisodeRecord(**e) for e in r["records"]))


def _transport_line(r: dict[str, Any], first: str) -> str:
    from coopmanip.learning.rl import summary_cells

    s = _transport_result(r).summary()
    ttg, outcomes = summary_cells(s)
    return (f"| {first} | {s['episodes']} | {100 * s['success_rate']:.0f}% | {ttg} | "
            f"{s['peak_force_mean_N']:.0f} / {s['peak_force_max_N']:.0f} | {s['falls']} | "
            f"{s['drops']} | {outcomes} |")


def _transport_head(first: str) -> str:
    cols = first.count("|") + 1 + 7
    return (f"| {first} | episodes | success | time to goal [s] | peak internal force mean / "
            "max [N] | falls | drops | outcomes |\n|" + "---|" * cols)


@_block("transport-table")
def _transport_table(res: Results) -> str:
    """Every Transport row: success, time to goal, peak force, falls, drops, outcomes."""
    rows = [_transport_head("operator | base")]
    for r in _transport_rows(res):
        rows.append(_transport_line(r, f"{r['row']} | {r['base_fidelity']}"))
    return "\n".join(rows)


@_block("transport-setup")
def _transport_setup(res: Results) -> str:
    d = res("transport")
    lo, hi = d["eval_seeds"]
    dm = d["demos"]
    tr = d["training"]
    fits = "; ".join(f"{name}: {m['demo_episodes']} episodes, {_n(m['demo_steps'])} steps, "
                     f"fit in {m['wall_s']:.0f} s to {100 * m['mode_accuracy']:.1f}% mode "
                     f"accuracy" for name, m in tr.items()
                     if "demo_steps" in m and "trackers" not in m)
    rnd = next(((name, m) for name, m in tr.items() if "trackers" in m), None)
    rnd_text = ""
    if rnd is not None:
        name, m = rnd
        rnd_text = (f" `{name}` learned from {m['demo_episodes']} expert episodes on the same "
                    f"seeds, {m['demo_episodes'] // len(m['trackers'])} under each of "
                    f"{len(m['trackers'])} trackers (the default; 1 mm / 1 deg of noise; 20 ms "
                    f"of latency with 5% of frames lost; all three), {m['demo_successes']} of "
                    f"which reached the goal ({_n(m['demo_steps'])} steps): noise injection.")
    dag = tr.get("bc-200 + dagger", {}).get("rounds", [])
    dag_text = ", ".join(f"{r['learner_successes']} of {r['learner_episodes']}" for r in dag)
    ppo = d.get("ppo")
    ppo_text = ""
    if ppo:
        t = ppo["train"]
        ppo_text = (f" PPO trained from scratch for {t['wall_s'] / 60:.0f} minutes "
                    f"({_n(t['timesteps'])} env steps, {t['steps_per_s']:.0f} steps/s on one "
                    f"core beside the other runs) with the hybrid action on `ideal`.")
    return _wrap_prose(f"""
Measured by `{d['command']}` (`benchmarks/results/transport.json`, commit
{str(d['commit'])[:7]}, {d['date']}, {d['machine']['cpus']} cores). Every row ran reset seeds
{lo} to {hi}, which no demonstration or DAgger episode used. The demonstrations:
{dm['episodes']} expert episodes at `ideal` (seeds {d['demo_seeds'][0]} to
{d['demo_seeds'][1]}; {dm['successes']} reached the goal), recorded with `{dm['command']}`;
the BC rows learned from the first N of them ({fits}).{rnd_text} DAgger started from BC-200; in its
rounds the learner drove and reached the goal in {dag_text or 'no'} episodes, labelled by the
expert.{ppo_text} The peak internal force is each episode's largest, {FORCE_SAMPLING}.""")


def _share(per: dict[str, int], top: int = 3) -> str:
    total = sum(per.values())
    if not total:
        return "-"
    items = sorted(per.items(), key=lambda kv: -kv[1])
    parts = [f"{label} {100 * k / total:.0f}%" if 100 * k / total >= 0.5 else f"{label} <1%"
             for label, k in items[:top]]
    if len(items) > top:
        parts.append(f"{len(items) - top} more")
    return ", ".join(parts)


@_block("transport-modes")
def _transport_modes(res: Results) -> str:
    """The modes each operator used in each phase (share of the phase's control steps)."""
    from coopmanip.envs.transport import PHASES

    phases = [p for p in PHASES if p != "done"]
    rows = ["| operator | base | " + " | ".join(phases) + " |", "|" + "---|" * (2 + len(phases))]
    for r in _transport_rows(res):
        hist = _transport_result(r).mode_histogram()
        cells = [_share(hist.get(p, {})) for p in phases]
        rows.append(f"| {r['row']} | {r['base_fidelity']} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _sweep_rows(res: Results) -> list[dict[str, Any]]:
    return list(res("transport")["sweep"])


def _sweep_groups(res: Results) -> list[list[dict[str, Any]]]:
    """The sweep's rows, one list per operator, its default tracker first."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in _sweep_rows(res):
        groups.setdefault(r["row"], []).append(r)
    return list(groups.values())


@_block("transport-sweep")
def _transport_sweep(res: Results) -> str:
    rows = [_transport_head("operator | tracker (`ideal`) | change [points]")]
    for group in _sweep_groups(res):
        base = _transport_result(group[0]).success_rate
        for r in group:
            pts = 100 * (_transport_result(r).success_rate - base)
            rows.append(_transport_line(r, f"{r['row']} | {r['condition']} | {pts:+.0f}"))
    return (_wrap_prose("Each condition changes the OptiTrack of the rows above as its name "
                        "says; the change is against the same operator on the default "
                        "tracker:") + "\n\n" + "\n".join(rows))


def _row(res: Results, name: str, fid: str) -> dict[str, Any] | None:
    return next((r for r in _transport_rows(res)
                 if r["row"] == name and r["base_fidelity"] == fid), None)


@_block("transport-targets")
def _transport_targets(res: Results) -> str:
    rows = ["| target | measured | met |", "|---|---|---|"]
    for name, fid, least in TRANSPORT_TARGETS:
        r = _row(res, name, fid)
        if r is None:
            rows.append(f"| {name} at {fid} >= {100 * least:.0f}% | not run | no |")
            continue
        k = sum(e["success"] for e in r["records"])
        rate = k / len(r["records"])
        rows.append(f"| {name} at {fid} >= {100 * least:.0f}% | {100 * rate:.0f}% ({k} of "
                    f"{len(r['records'])}) | {'yes' if rate >= least else 'no'} |")
    for group in _sweep_groups(res):
        base = _transport_result(group[0]).success_rate
        worst = min(group[1:], key=lambda r: _transport_result(r).success_rate)
        cost = 100 * (base - _transport_result(worst).success_rate)
        rows.append(f"| tracker sweep costs `{group[0]['row']}` <= "
                    f"{TRANSPORT_SWEEP_COST:.0f} points | {max(0.0, cost):.0f} points (worst: "
                    f"{worst['condition']}) | {'yes' if cost <= TRANSPORT_SWEEP_COST else 'no'} |")
    return "\n".join(rows)


@_block("transport-summary")
def _transport_summary(res: Results) -> str:
    """README's Transport rows: the expert and BC-200 at both bases."""
    d = res("transport")
    lo, hi = d["eval_seeds"]
    rows = [_transport_head("operator | base")]
    for name in ("scripted", "bc-200", "bc-200 (randomised tracker)", "bc-200 + dagger"):
        for fid in ("ideal", "gait"):
            r = _row(res, name, fid)
            if r is not None:
                rows.append(_transport_line(r, f"{name} | {fid}"))
    return (_wrap_prose(f"Measured (`benchmarks/results/transport.json`, commit "
                        f"{str(d['commit'])[:7]}, {d['date']}) on `paper-real` with OptiTrack, "
                        f"reset seeds {lo} to {hi}, which no demonstration used; BC-200 learned "
                        "from 200 expert episodes at `ideal` and never ran on `gait` before. "
                        "Every row, PPO and random included, the modes used per phase and the "
                        "tracker sweep: [benchmarks/transport.md](benchmarks/transport.md).")
            + "\n\n" + "\n".join(rows))


# ------------------------------------------------------------------------------ rewrite

def _spans(text: str) -> list[tuple[str, int, int, int]]:
    """Every block of ``text``: (name, start of marker, start of content, end of content)."""
    out = []
    for m in START.finditer(text):
        end = text.find(END, m.end())
        nxt = START.search(text, m.end())
        if end < 0 or (nxt is not None and nxt.start() < end):
            line = text.count("\n", 0, m.start()) + 1
            raise ConfigError(f"line {line}: block {m.group(1)!r} has no '{END}' before the "
                              "next block")
        out.append((m.group(1), m.start(), m.end(), end))
    return out


def rewrite(text: str, results: Results) -> tuple[str, list[tuple[str, int, str]]]:
    """``text`` with every generated block rewritten, and the blocks that changed.

    Returns:
        The new text, and for each block whose text changed: its name, its line (1-based) and
        a short unified diff of the old and the new text.

    Raises:
        ConfigError: an unknown block name, a block without its end marker, or a results file
            a block needs that does not exist.
    """
    out, pos, changed = [], 0, []
    for name, start, a, b in _spans(text):
        if name not in BLOCKS:
            raise ConfigError(f"unknown generated block {name!r}; known blocks: "
                              f"{', '.join(sorted(BLOCKS))}")
        new = BLOCKS[name](results).strip("\n")
        old = text[a:b]
        body = f"\n{new}\n" if "\n" in new else new
        line_start = text.rfind("\n", 0, start) + 1
        if "\n" not in new and not text[line_start:start].strip():
            # Markdown reads a line that opens with an HTML comment as a raw HTML block
            raise ConfigError(f"line {text.count(chr(10), 0, start) + 1}: the one-line block "
                              f"{name!r} opens its line; put text before its marker")
        if old != body:
            diff = "\n".join(difflib.unified_diff(old.strip("\n").splitlines(),
                                                  new.splitlines(), "published", "from results",
                                                  lineterm="", n=0))
            changed.append((name, text.count("\n", 0, start) + 1, diff))
        out += [text[pos:a], body]
        pos = b
    out.append(text[pos:])
    return "".join(out), changed


def doc_files(root: str | Path) -> list[Path]:
    """The files :data:`DOCS` names under ``root`` that exist, sorted."""
    root = Path(root)
    return sorted({p for pattern in DOCS for p in root.glob(pattern) if p.is_file()})


def publish(root: str | Path = ".", check: bool = False,
            results: str | Path | None = None) -> list[str]:
    """Rewrite (or, with ``check``, compare) every generated block under ``root``.

    Args:
        root: the repository root (README.md, docs/, benchmarks/).
        check: write nothing; report what differs.
        results: the results folder (default ``ROOT/benchmarks/results``).

    Returns:
        One line per problem: a block whose text differs from its results (with ``check``; else
        the blocks rewritten), a registered block published nowhere.
    """
    root = Path(root)
    res = Results(results if results is not None else root / RESULTS)
    problems: list[str] = []
    seen: set[str] = set()
    for path in doc_files(root):
        text = path.read_text()
        new, changed = rewrite(text, res)
        seen.update(name for name, *_ in _spans(text))
        rel = path.relative_to(root)
        for name, line, diff in changed:
            verb = "differs from its results" if check else "rewritten"
            problems.append(f"{rel}:{line}: block {name!r} {verb}\n{diff}")
        if changed and not check:
            path.write_text(new)
    for name in sorted(set(BLOCKS) - seen):
        problems.append(f"block {name!r} is published nowhere (no marker in "
                        f"{', '.join(DOCS)})")
    return problems


def _cmd(args: argparse.Namespace) -> int:
    problems = publish(args.root, check=args.check)
    for p in problems:
        print(p)
    if args.check:
        if problems:
            print(f"coopmanip publish --check: {len(problems)} block(s) disagree with "
                  f"{RESULTS}/ (run coopmanip publish)")
            return 1
        print(f"coopmanip publish --check: every generated block agrees with {RESULTS}/")
        return 0
    missing = [p for p in problems if "published nowhere" in p]
    print(f"coopmanip publish: {len(problems) - len(missing)} block(s) rewritten")
    return 1 if missing else 0


def add_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``publish`` sub-command on the ``coopmanip`` parser's sub-parsers."""
    p = subparsers.add_parser(
        "publish", help="rewrite the docs' generated figures from benchmarks/results/*.json",
        description="Rewrite every generated block (<!-- generated: NAME (coopmanip publish) "
                    "-->) in README.md, docs/*.md and benchmarks/*.md from the JSON files in "
                    "benchmarks/results/. With --check, write nothing and exit 1 if any block "
                    "differs.")
    p.add_argument("--check", action="store_true",
                   help="write nothing; list the blocks that differ and exit 1 if any")
    p.add_argument("--root", default=".", help="the repository root (default: .)")
    p.set_defaults(func=_cmd)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m coopmanip.publish [--check]``."""
    import sys

    parser = argparse.ArgumentParser(prog="coopmanip")
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["publish", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"coopmanip publish: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["BLOCKS", "DOCS", "FORCE_SAMPLING", "Results", "add_cli", "doc_files", "publish",
           "rewrite", "wrap"]
