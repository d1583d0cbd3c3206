"""Teleoperation scripts: a YAML timeline of commands, its parser, and the operator that plays it.

A script is a file like::

    name: fig7_roll
    description: Figure 7, bimanual roll of the held bar and back.
    scene: fixed-pair            # a preset (optional if the replay names one: --scene wins)
    base_fidelity: ideal         # optional: gait | ideal (default: the scene's)
    localisation: ground-truth   # optional: optitrack (default) | ground-truth | optitrack-markers
    grasp: contact               # optional: weld (default) | contact (replay --grasp wins)
    seed: 0                      # optional (default 0)
    initial_mode: 4 bimanual r1+r2   # optional: the mode before the first step (default id 0)
    steps:
      - {duration: 3.0, label: settle}
      - {duration: 2.0, mode: 4 bimanual r1+r2, axes: {roll: 0.5}, label: roll up}
      - {time: 8.0, duration: 2.0, mode: [4, 0], axes: [0, 0, 0, -0.5, 0, 0]}
      - {duration: 1.0, grip: {r1: 0, r2: 0}}
    checks:                      # what the replay must meet (CI checks them)
      - where: {groups: [4], labels: [roll up]}
        max: {ee_tracking_rms_mm: 3, internal_force_max_N: 20}
    plot: circle                 # circle | sequence | following | ee_axes (default sequence)

Timeline rules. Every step is processed at the env's control rate (20 Hz by default). A step
with ``time`` starts at that absolute time [s]; without it, it starts where the previous step
ends. A step lasts ``duration`` [s], or, without one, until the next step's ``time`` (or the
script's ``end``). Gaps between steps hold zero axes in the last mode with the last grip. A
step's ``mode`` is a label (``'4 bimanual r1+r2'``) or ``[group, target]`` (``target`` counts
from 0 inside the group, in :func:`~coopmanip.controllers.modes.enumerate_modes` order); without
one the step keeps the previous mode. ``axes`` is a mapping of axis names (``x``, ``y``, ``z``,
``roll``, ``pitch``, ``yaw``; the others are 0) or a list of six numbers in [-1, 1]; without it
the axes are 0. ``grip`` is a mapping arm -> 0 (open) / 1 (close), or one value per arm; it
persists until a later step changes it (the initial grip is the scene's start: closed when it
starts grasped). Times must be multiples of the control period.

Everything is checked before anything runs: :func:`load_script` checks the file's structure and
:func:`compile_timeline` checks it against a scene; a mistake raises
:class:`~coopmanip.errors.ScriptError` with a one-line message that names the step and the
field.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.controllers.coupling import AXES
from coopmanip.controllers.grasp import GRASPS
from coopmanip.controllers.modes import Mode, enumerate_modes, mode_groups
from coopmanip.errors import CoopManipError, ScriptError, choices
from coopmanip.models.config import BASE_FIDELITIES, OBJECT_STARTS, SceneConfig, scene_preset
from coopmanip.policies.operator import Command

LOCALISATIONS = ("optitrack", "ground-truth", "optitrack-markers")
PLOTS = ("sequence", "circle", "following", "ee_axes")
#: metrics a check may bound (see :mod:`coopmanip.experiments.metrics`)
CHECK_METRICS = (
    "ee_tracking_rms_mm", "ee_tracking_max_mm", "circle_error_max_mm", "radial_error_max_mm",
    "internal_force_max_N", "formation_pos_rms_cm", "formation_pos_max_cm",
    "formation_yaw_rms_deg", "formation_yaw_max_deg", "object_motion_max_mm", "drops", "falls",
    "slips", "in_hand_shift_max_mm", "in_hand_turn_max_deg",
)
STEP_FIELDS = ("time", "duration", "mode", "axes", "grip", "label")
TOP_FIELDS = ("name", "description", "scene", "task", "base_fidelity", "localisation", "grasp",
              "start",
              "seed", "control_hz", "rate_limits", "initial_mode", "end", "steps", "checks",
              "plot")
RATE_LIMIT_FIELDS = ("ee_linear", "object_linear", "object_angular", "base_vx", "base_vy",
                     "base_yaw_rate")
WHERE_FIELDS = ("groups", "labels", "from", "until", "grasp")
_TIME_TOL = 1e-6  # [control periods]: how far a time may be from a multiple of the period


# ---------------------------------------------------------------------------------- the file


@dataclass(frozen=True)
class Step:
    """One step of a script, as written (checked for types, not yet against a scene).

    Attributes:
        index: 1-based position in the file's ``steps`` (error messages name it).
        time: absolute start [s], or ``None`` (start where the previous step ends).
        duration: length [s], or ``None`` (until the next step's ``time``).
        mode: a label, a ``(group, target)`` pair, or ``None`` (keep the previous mode).
        axes: six values in [-1, 1], or ``None`` (zeros).
        grip: arm name -> 0/1, or one value per arm as a tuple, or ``None`` (keep).
        label: a name for plots and checks, or ``None``.
    """

    index: int
    time: float | None = None
    duration: float | None = None
    mode: str | tuple[int, int] | None = None
    axes: tuple[float, ...] | None = None
    grip: Mapping[str, int] | tuple[int, ...] | None = None
    label: str | None = None


@dataclass(frozen=True)
class Check:
    """Upper bounds on metrics over the samples of the segments a ``where`` selects.

    Attributes:
        index: 1-based position in the file's ``checks``.
        groups: mode groups the segments must be in (empty: any).
        labels: step labels the segments must carry (empty: any).
        t_from / t_until: only samples with ``t_from <= t < t_until`` [s].
        grasps: the grasp kinds (``'weld'``, ``'contact'``) of the runs the check applies to
            (empty: any); in a run with another grasp the check is left out.
        max: metric name -> upper bound (see :data:`CHECK_METRICS`).
    """

    index: int
    groups: tuple[int, ...] = ()
    labels: tuple[str, ...] = ()
    t_from: float = 0.0
    t_until: float = math.inf
    grasps: tuple[str, ...] = ()
    max: Mapping[str, float] = field(default_factory=dict)

    def applies(self, grasp: str) -> bool:
        """Whether the check applies to a run whose hands hold by ``grasp``."""
        return not self.grasps or grasp in self.grasps

    def describe(self) -> str:
        parts = []
        if self.groups:
            parts.append("groups " + ",".join(str(g) for g in self.groups))
        if self.labels:
            parts.append("labels " + ", ".join(self.labels))
        if self.t_from > 0:
            parts.append(f"t >= {self.t_from:g} s")
        if math.isfinite(self.t_until):
            parts.append(f"t < {self.t_until:g} s")
        if self.grasps:
            parts.append("grasp " + ", ".join(self.grasps))
        return "; ".join(parts) or "all"


@dataclass(frozen=True)
class Script:
    """A parsed script (see the module docstring for the format).

    Attributes:
        name: the script's name (outputs are named after it).
        source: where it came from (a path or ``'<string>'``), for messages.
        scene: a preset name, or ``None`` when the file has none (then the replay must name
            one: ``scene_config(scene)``, ``coopmanip replay --scene``).
        task: the task the session ran (a registered name; ``'teleop'`` by default): its
            scene options (Transport's free start and goal stand) and observation come with it.
        base_fidelity / localisation / start / grasp: env options (``None``: the env's
            default; ``grasp``: ``'weld'`` or ``'contact'``).
        seed: the reset seed.
        control_hz: the command rate [Hz].
        rate_limits: overrides of :class:`~coopmanip.controllers.coupling.RateLimits` fields.
        initial_mode: the mode before the first step (label or (group, target)), or ``None``.
        end: the end of the timeline [s], or ``None`` (the last step's end).
        steps, checks: as parsed.
        plot: which experiment plot to draw (:data:`PLOTS`).
        description: free text.
    """

    name: str
    source: str
    scene: str | None
    steps: tuple[Step, ...]
    task: str = "teleop"
    base_fidelity: str | None = None
    localisation: str = "optitrack"
    start: str | None = None
    grasp: str | None = None
    seed: int = 0
    control_hz: float = 20.0
    rate_limits: Mapping[str, float] = field(default_factory=dict)
    initial_mode: str | tuple[int, int] | None = None
    end: float | None = None
    checks: tuple[Check, ...] = ()
    plot: str = "sequence"
    description: str = ""

    def scene_config(self, scene: str | None = None, base_fidelity: str | None = None
                     ) -> SceneConfig:
        """The scene this script runs in (``scene``/``base_fidelity`` override the file's: a
        ``scene`` given here wins over the file's ``scene`` field, silently, as ``replay
        --scene`` documents).

        Raises:
            ScriptError: no scene at all (the file has no ``scene`` field and none is given),
                or an unknown preset.
        """
        import dataclasses

        name = scene or self.scene
        if name is None:
            raise ScriptError(f"{self.source}: field 'scene' is missing and no scene was given; "
                              "name a preset in the script (e.g. 'scene: paper-real') or pass "
                              "one (coopmanip replay --scene paper-real)")
        try:
            cfg = scene_preset(name)
        except CoopManipError as exc:
            raise ScriptError(f"{self.source}: field 'scene': {exc}") from None
        fid = base_fidelity or self.base_fidelity
        if fid is not None:
            cfg = dataclasses.replace(cfg, base_fidelity=fid)
        if self.start is not None:
            cfg = dataclasses.replace(cfg, start=self.start)
        return cfg


def _where(step: int | None, fname: str) -> str:
    return f"step {step}: field '{fname}'" if step is not None else f"field '{fname}'"


def _number(value: object, where: str, *, lo: float | None = None, lo_open: bool = False,
            hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScriptError(f"{where} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ScriptError(f"{where} must be finite, got {value!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ScriptError(f"{where} = {value!r} must be {'>' if lo_open else '>='} {lo:g}")
    if hi is not None and v > hi:
        raise ScriptError(f"{where} = {value!r} must be <= {hi:g}")
    return v


def _mode_ref(value: object, where: str) -> str | tuple[int, int]:
    if isinstance(value, str) and value.strip():
        return value.strip()
    if (isinstance(value, (list, tuple)) and len(value) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        return (int(value[0]), int(value[1]))
    raise ScriptError(f"{where} must be a mode label (e.g. '4 bimanual r1+r2') or "
                      f"[group, target], got {value!r}")


def _axes(value: object, where: str) -> tuple[float, ...]:
    if isinstance(value, Mapping):
        out = [0.0] * 6
        for k, v in value.items():
            if k not in AXES:
                raise ScriptError(f"{where}: unknown axis {k!r}; valid axes: {choices(AXES)}")
            out[AXES.index(k)] = _number(v, f"{where}: axis '{k}'", lo=-1.0, hi=1.0)
        return tuple(out)
    if isinstance(value, (list, tuple)):
        if len(value) != 6:
            raise ScriptError(f"{where} must list 6 values ({', '.join(AXES)}), got "
                              f"{len(value)}")
        return tuple(_number(v, f"{where}: axis '{a}'", lo=-1.0, hi=1.0)
                     for a, v in zip(AXES, value))
    raise ScriptError(f"{where} must be a mapping of axis names ({', '.join(AXES)}) to values "
                      f"in [-1, 1], or a list of 6 values, got {value!r}")


_GRIP_WORDS = {"open": 0, "close": 1, "closed": 1}


def _grip_value(v: object, where: str) -> int:
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, int) and v in (0, 1):
        return v
    if isinstance(v, str) and v in _GRIP_WORDS:
        return _GRIP_WORDS[v]
    raise ScriptError(f"{where} must be 0/1, true/false or 'open'/'close', got {v!r}")


def _grip(value: object, where: str) -> Mapping[str, int] | tuple[int, ...]:
    if isinstance(value, Mapping):
        return {str(k): _grip_value(v, f"{where}: arm '{k}'") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return tuple(_grip_value(v, f"{where}[{i}]") for i, v in enumerate(value))
    raise ScriptError(f"{where} must map arm names to 0/1 or list one value per arm, got "
                      f"{value!r}")


def _parse_step(raw: object, index: int) -> Step:
    if not isinstance(raw, Mapping):
        raise ScriptError(f"step {index} must be a mapping with fields {choices(STEP_FIELDS)}, "
                          f"got {raw!r}")
    for k in raw:
        if k not in STEP_FIELDS:
            raise ScriptError(f"step {index}: unknown field {k!r}; valid fields: "
                              f"{choices(STEP_FIELDS)}")
    if "time" not in raw and "duration" not in raw:
        raise ScriptError(f"step {index}: field 'duration' (or 'time') is missing; a step needs "
                          f"one of them")
    kw: dict[str, Any] = {"index": index}
    if "time" in raw:
        kw["time"] = _number(raw["time"], _where(index, "time"), lo=0.0)
    if "duration" in raw:
        kw["duration"] = _number(raw["duration"], _where(index, "duration"), lo=0.0,
                                 lo_open=True)
    if "mode" in raw:
        kw["mode"] = _mode_ref(raw["mode"], _where(index, "mode"))
    if "axes" in raw:
        kw["axes"] = _axes(raw["axes"], _where(index, "axes"))
    if "grip" in raw:
        kw["grip"] = _grip(raw["grip"], _where(index, "grip"))
    if "label" in raw:
        if not isinstance(raw["label"], str) or not raw["label"].strip():
            raise ScriptError(f"{_where(index, 'label')} must be non-empty text, got "
                              f"{raw['label']!r}")
        kw["label"] = raw["label"].strip()
    return Step(**kw)


def _parse_check(raw: object, index: int) -> Check:
    where = f"checks[{index}]"
    if not isinstance(raw, Mapping) or set(raw) - {"where", "max"} or "max" not in raw:
        raise ScriptError(f"{where} must be a mapping with fields 'where' (optional) and 'max', "
                          f"got {raw!r}")
    sel = raw.get("where", "all")
    kw: dict[str, Any] = {"index": index}
    if sel != "all":
        if not isinstance(sel, Mapping):
            raise ScriptError(f"{where}: field 'where' must be 'all' or a mapping with fields "
                              f"{choices(WHERE_FIELDS)}, got {sel!r}")
        for k, v in sel.items():
            if k not in WHERE_FIELDS:
                raise ScriptError(f"{where}: field 'where': unknown field {k!r}; valid fields: "
                                  f"{choices(WHERE_FIELDS)}")
            if k == "groups":
                if not (isinstance(v, list) and v and all(isinstance(g, int) and 1 <= g <= 6
                                                          for g in v)):
                    raise ScriptError(f"{where}: field 'groups' must list groups 1 to 6, got "
                                      f"{v!r}")
                kw["groups"] = tuple(v)
            elif k == "labels":
                if not (isinstance(v, list) and v and all(isinstance(s, str) for s in v)):
                    raise ScriptError(f"{where}: field 'labels' must list step labels, got "
                                      f"{v!r}")
                kw["labels"] = tuple(v)
            elif k == "grasp":
                if not (isinstance(v, list) and v and all(g in GRASPS for g in v)):
                    raise ScriptError(f"{where}: field 'grasp' must list grasp kinds "
                                      f"({choices(GRASPS)}), got {v!r}")
                kw["grasps"] = tuple(v)
            elif k == "from":
                kw["t_from"] = _number(v, f"{where}: field 'from'", lo=0.0)
            else:
                kw["t_until"] = _number(v, f"{where}: field 'until'", lo=0.0, lo_open=True)
    bounds = raw["max"]
    if not isinstance(bounds, Mapping) or not bounds:
        raise ScriptError(f"{where}: field 'max' must map metric names to upper bounds, got "
                          f"{bounds!r}")
    out = {}
    for k, v in bounds.items():
        if k not in CHECK_METRICS:
            raise ScriptError(f"{where}: field 'max': unknown metric {k!r}; valid metrics: "
                              f"{choices(CHECK_METRICS)}")
        out[k] = _number(v, f"{where}: field 'max': metric '{k}'", lo=0.0)
    kw["max"] = out
    return Check(**kw)


def parse_script(data: object, source: str = "<string>", name: str | None = None) -> Script:
    """A :class:`Script` from the parsed YAML document ``data`` (a mapping).

    Args:
        data: the document (what ``yaml.safe_load`` returns).
        source: where it came from, for messages.
        name: the script's name when the document has none (a file's stem).

    Raises:
        ScriptError: naming the step (or top-level field) and the field at fault.
    """
    try:
        return _parse_script(data, source, name)
    except ScriptError as exc:
        msg = str(exc)
        if not msg.startswith(source):
            raise ScriptError(f"{source}: {msg}") from None
        raise


def _parse_script(data: object, source: str, name: str | None) -> Script:
    if not isinstance(data, Mapping):
        raise ScriptError(f"a script must be a YAML mapping with fields {choices(TOP_FIELDS)}, "
                          f"got {type(data).__name__}")
    for k in data:
        if k not in TOP_FIELDS:
            raise ScriptError(f"unknown field {k!r}; valid fields: {choices(TOP_FIELDS)}")
    kw: dict[str, Any] = {"source": source}
    nm = data.get("name", name)
    if not isinstance(nm, str) or not nm.strip() or any(c in nm for c in "/\\ "):
        raise ScriptError(f"field 'name' must be a word without spaces or slashes, got {nm!r}")
    kw["name"] = nm.strip()
    # optional: a replay can name the scene instead (Script.scene_config checks there is one)
    scene = data.get("scene")
    if scene is not None and not isinstance(scene, str):
        raise ScriptError(f"field 'scene' must be a preset name, got {scene!r}")
    kw["scene"] = scene
    for fname, valid in (("base_fidelity", BASE_FIDELITIES), ("localisation", LOCALISATIONS),
                         ("start", OBJECT_STARTS), ("plot", PLOTS), ("grasp", GRASPS)):
        if fname in data:
            if data[fname] not in valid:
                raise ScriptError(f"field {fname!r} = {data[fname]!r} is not allowed; valid "
                                  f"values: {choices(valid)}")
            kw[fname] = data[fname]
    if "task" in data:
        from coopmanip.envs.tasks import TASKS

        if data["task"] not in TASKS:
            raise ScriptError(f"field 'task' = {data['task']!r} is not allowed; valid values: "
                              f"{choices(TASKS)}")
        kw["task"] = data["task"]
    if "description" in data:
        kw["description"] = str(data["description"]).strip()
    if "seed" in data:
        s = data["seed"]
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ScriptError(f"field 'seed' must be an integer >= 0, got {s!r}")
        kw["seed"] = s
    if "control_hz" in data:
        kw["control_hz"] = _number(data["control_hz"], "field 'control_hz'", lo=0.0,
                                   lo_open=True, hi=1000.0)
    if "rate_limits" in data:
        rl = data["rate_limits"]
        if not isinstance(rl, Mapping):
            raise ScriptError(f"field 'rate_limits' must map {choices(RATE_LIMIT_FIELDS)} to "
                              f"rates, got {rl!r}")
        for k, v in rl.items():
            if k not in RATE_LIMIT_FIELDS:
                raise ScriptError(f"field 'rate_limits': unknown field {k!r}; valid fields: "
                                  f"{choices(RATE_LIMIT_FIELDS)}")
            _number(v, f"field 'rate_limits': '{k}'", lo=0.0)
        kw["rate_limits"] = {k: float(v) for k, v in rl.items()}
    if "initial_mode" in data:
        kw["initial_mode"] = _mode_ref(data["initial_mode"], "field 'initial_mode'")
    if "end" in data:
        kw["end"] = _number(data["end"], "field 'end'", lo=0.0, lo_open=True)
    steps = data.get("steps")
    if not isinstance(steps, list) or not steps:
        raise ScriptError(f"field 'steps' must be a non-empty list of steps, got {steps!r}")
    kw["steps"] = tuple(_parse_step(s, i + 1) for i, s in enumerate(steps))
    checks = data.get("checks", [])
    if not isinstance(checks, list):
        raise ScriptError(f"field 'checks' must be a list, got {checks!r}")
    kw["checks"] = tuple(_parse_check(c, i + 1) for i, c in enumerate(checks))
    return Script(**kw)


def load_script(path_or_name: str | Path) -> Script:
    """Load a script file, or a shipped script by name (``'fig9_sequence'``).

    Raises:
        ScriptError: the file is missing (the message lists the shipped names), is not valid
            YAML (the message gives the line), or is malformed.
    """
    p = Path(path_or_name)
    if p.is_file():
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ScriptError(f"{p}: not a UTF-8 text file ({exc.reason} at byte "
                              f"{exc.start})") from None
        source, stem = str(p), p.stem
    else:
        shipped = shipped_scripts()
        key = p.stem if p.suffix in (".yaml", ".yml") and p.parent == Path(".") else str(p)
        if key not in shipped:
            raise ScriptError(f"no script file {str(p)!r} and no shipped script of that name; "
                              f"shipped scripts: {choices(shipped)}")
        text, source, stem = shipped[key].read_text(encoding="utf-8"), f"{key}.yaml", key
    return loads_script(text, source, stem)


def loads_script(text: str, source: str = "<string>", name: str | None = None) -> Script:
    """Parse a script from YAML text (see :func:`load_script`)."""
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScriptError(f"{source}: not valid YAML: {where}{problem}") from None
    return parse_script(data, source, name)


def shipped_scripts() -> dict[str, Path]:
    """The scripts shipped with the package: name -> path."""
    root = resources.files("coopmanip.policies") / "scripts"
    out = {}
    for entry in sorted(root.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            out[entry.name[:-5]] = Path(str(entry))
    return out


# ---------------------------------------------------------------------------------- timeline


@dataclass(frozen=True)
class Segment:
    """A run of control steps with one command.

    Attributes:
        start / stop: first control step and one past the last (step k spans
            ``[k dt, (k + 1) dt)``).
        mode: the mode id.
        axes: shape (6,) in [-1, 1].
        grip: one 0/1 per robot.
        label: the step's label, an automatic one, or ``'hold'`` for a gap.
        step: the script step (1-based), or ``None`` for a gap.
    """

    start: int
    stop: int
    mode: int
    axes: tuple[float, ...]
    grip: tuple[int, ...]
    label: str
    step: int | None


@dataclass(frozen=True)
class Timeline:
    """A script compiled against a scene: what to send at every control step.

    Attributes:
        segments: contiguous, covering steps ``0 .. n_steps - 1``.
        control_dt: the control period [s].
        modes: the scene's modes.
        robots: robot names, in grip order.
        initial_mode: the mode id the env is reset into: the script's ``initial_mode``, else
            the first segment's.
    """

    segments: tuple[Segment, ...]
    control_dt: float
    modes: tuple[Mode, ...]
    robots: tuple[str, ...]
    initial_mode: int = 0

    @property
    def n_steps(self) -> int:
        return self.segments[-1].stop if self.segments else 0

    @property
    def duration(self) -> float:
        """[s]"""
        return self.n_steps * self.control_dt

    def segment_at(self, k: int) -> Segment:
        for s in self.segments:
            if s.start <= k < s.stop:
                return s
        raise ScriptError(f"control step {k} is outside the timeline (0..{self.n_steps - 1})")

    def segment_index(self) -> np.ndarray:
        """The segment of every control step, shape (n_steps,) int."""
        out = np.empty(self.n_steps, dtype=int)
        for i, s in enumerate(self.segments):
            out[s.start:s.stop] = i
        return out


def resolve_mode(ref: str | tuple[int, int], modes: Sequence[Mode], where: str,
                 scene: str) -> Mode:
    """The mode a script names: by label or by ``(group, target)``."""
    if isinstance(ref, str):
        for m in modes:
            if m.label == ref:
                return m
        raise ScriptError(f"{where}: unknown mode label {ref!r} in scene {scene!r}; valid "
                          f"labels: {choices(m.label for m in modes)}")
    group, target = ref
    groups = mode_groups(modes)
    if group not in groups:
        raise ScriptError(f"{where}: group {group} has no mode in scene {scene!r}; valid "
                          f"groups: {choices(groups)}")
    same = [m for m in modes if m.group == group]
    if not 0 <= target < len(same):
        raise ScriptError(f"{where}: group {group} target {target} is out of range in scene "
                          f"{scene!r}; valid targets: 0 to {len(same) - 1} "
                          f"({choices(m.label for m in same)})")
    return same[target]


def _ticks(t: float, dt: float, where: str) -> int:
    k = t / dt
    if abs(k - round(k)) > _TIME_TOL:
        raise ScriptError(f"{where} = {t:g} s is not a multiple of the control period "
                          f"{dt:g} s ({1 / dt:g} Hz)")
    return int(round(k))


def _auto_label(mode: Mode, axes: tuple[float, ...]) -> str:
    moving = [f"{a} {v:+g}" for a, v in zip(AXES, axes) if v != 0.0]
    return mode.label + (": " + ", ".join(moving) if moving else "")


def compile_timeline(script: Script, scene: SceneConfig | None = None) -> Timeline:
    """Check ``script`` against ``scene`` (default: its own) and compile its timeline.

    Raises:
        ScriptError: an unknown mode or arm, overlapping steps, a step without an end, a time
            that is not a multiple of the control period (message: the step and the field).
    """
    try:
        return _compile(script, scene)
    except ScriptError as exc:
        msg = str(exc)
        if not msg.startswith(script.source):
            raise ScriptError(f"{script.source}: {msg}") from None
        raise


def _compile(script: Script, scene: SceneConfig | None) -> Timeline:
    cfg = scene if scene is not None else script.scene_config()
    try:
        modes = enumerate_modes(cfg)
    except CoopManipError as exc:
        raise ScriptError(f"field 'scene': {exc}") from None
    names = tuple(r.name for r in cfg.robots)
    physics_hz = 1.0 / cfg.timestep
    n_sub = physics_hz / script.control_hz
    if abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
        raise ScriptError(f"field 'control_hz' = {script.control_hz:g} must divide the physics "
                          f"rate {physics_hz:g} Hz")
    dt = round(n_sub) * cfg.timestep
    mode = (resolve_mode(script.initial_mode, modes, "field 'initial_mode'", cfg.name)
            if script.initial_mode is not None else modes[0])
    grip = tuple(1 if cfg.start == "grasped" else 0 for _ in names)
    zero = (0.0,) * 6
    segs: list[Segment] = []
    t = 0  # the current end of the timeline [control steps]
    steps = script.steps
    for i, st in enumerate(steps):
        start = t
        if st.time is not None:
            start = _ticks(st.time, dt, _where(st.index, "time"))
            if start < t:
                raise ScriptError(f"{_where(st.index, 'time')} = {st.time:g} s is before the "
                                  f"end of the previous step ({t * dt:g} s); steps must not "
                                  f"overlap")
        if st.duration is not None:
            stop = start + _ticks(st.duration, dt, _where(st.index, "duration"))
            if stop == start:
                raise ScriptError(f"{_where(st.index, 'duration')} = {st.duration:g} s is "
                                  f"shorter than one control period ({dt:g} s)")
        else:
            nxt = steps[i + 1] if i + 1 < len(steps) else None
            if nxt is not None and nxt.time is not None:
                stop = _ticks(nxt.time, dt, _where(nxt.index, "time"))
            elif nxt is None and script.end is not None:
                stop = _ticks(script.end, dt, "field 'end'")
            else:
                raise ScriptError(f"{_where(st.index, 'duration')} is missing and the "
                                  f"{'next step has no time' if nxt else 'script has no end'}; "
                                  f"the step has no end")
            if stop <= start:
                raise ScriptError(f"{_where(st.index, 'time')}: the step would end at "
                                  f"{stop * dt:g} s, not after its start {start * dt:g} s")
        if start > t:  # a gap: zero axes in the last mode
            segs.append(Segment(t, start, mode.id, zero, grip, "hold", None))
        if st.mode is not None:
            mode = resolve_mode(st.mode, modes, _where(st.index, "mode"), cfg.name)
        if st.grip is not None:
            grip = _resolve_grip(st.grip, names, grip, _where(st.index, "grip"))
        axes = st.axes if st.axes is not None else zero
        label = st.label or _auto_label(mode, axes)
        segs.append(Segment(start, stop, mode.id, tuple(axes), grip, label, st.index))
        t = stop
    if script.end is not None:
        end = _ticks(script.end, dt, "field 'end'")
        if end < t:
            raise ScriptError(f"field 'end' = {script.end:g} s is before the end of the last "
                              f"step ({t * dt:g} s)")
        if end > t:
            segs.append(Segment(t, end, mode.id, zero, grip, "hold", None))
    initial = (resolve_mode(script.initial_mode, modes, "field 'initial_mode'", cfg.name).id
               if script.initial_mode is not None else segs[0].mode)
    return Timeline(tuple(segs), dt, modes, names, initial)


def _resolve_grip(grip: Mapping[str, int] | tuple[int, ...], names: tuple[str, ...],
                  current: tuple[int, ...], where: str) -> tuple[int, ...]:
    if isinstance(grip, tuple):
        if len(grip) != len(names):
            raise ScriptError(f"{where} lists {len(grip)} values; the scene has {len(names)} "
                              f"arms ({', '.join(names)})")
        return grip
    out = list(current)
    for arm, v in grip.items():
        if arm not in names:
            raise ScriptError(f"{where}: unknown arm {arm!r}; valid arms: {choices(names)}")
        out[names.index(arm)] = v
    return tuple(out)


class ScriptedOperator:
    """An operator that plays a :class:`Timeline`, one control step per :meth:`act` (the
    observation is not read); :meth:`reset` starts it again from its first step.

    The same command as every other operator (:class:`~coopmanip.policies.operator.Command`):
    ``{"mode": int, "axes": float32 (6,), "grip": int8 (n,)}``, with the event ``'mode'`` on a
    step whose mode differs from the one before.
    """

    def __init__(self, timeline: Timeline) -> None:
        self.timeline = timeline
        self._index = timeline.segment_index()
        self._actions = [
            {"mode": s.mode, "axes": np.asarray(s.axes, dtype=np.float32),
             "grip": np.asarray(s.grip, dtype=np.int8)}
            for s in timeline.segments
        ]
        self.k = 0

    def __len__(self) -> int:
        return self.timeline.n_steps

    def reset(self, obs: Mapping[str, Any] | None = None,
              info: Mapping[str, Any] | None = None) -> None:
        """Back to the first control step."""
        self.k = 0

    def act(self, obs: Mapping[str, Any] | None = None) -> Command:
        """The next control step's command.

        Raises:
            ScriptError: the timeline has no steps left.
        """
        a = self.action_at(self.k)
        prev = self._actions[self._index[self.k - 1]]["mode"] if self.k > 0 else None
        self.k += 1
        return Command(a, ("mode",) if prev is not None and prev != a["mode"] else ())

    def action_at(self, k: int) -> dict[str, Any]:
        """The action of control step ``k`` (0-based), a fresh dict each call."""
        if not 0 <= k < len(self._index):
            raise ScriptError(f"control step {k} is outside the timeline "
                              f"(0..{len(self._index) - 1})")
        a = self._actions[self._index[k]]
        return {"mode": a["mode"], "axes": a["axes"].copy(), "grip": a["grip"].copy()}

    def close(self) -> None:
        """Nothing to release."""


def dump_script(script_fields: Mapping[str, Any]) -> str:
    """YAML text of a script document (mappings in flow style per step, one step a line)."""
    import yaml

    head = {k: v for k, v in script_fields.items() if k not in ("steps", "checks")}
    text = yaml.safe_dump(head, sort_keys=False, default_flow_style=False, width=100)
    steps = script_fields.get("steps", [])
    text += "steps:\n"
    for st in steps:
        line = yaml.safe_dump(dict(st), default_flow_style=True, sort_keys=False,
                              width=10_000).strip()
        text += f"  - {line}\n"
    if script_fields.get("checks"):
        text += yaml.safe_dump({"checks": list(script_fields["checks"])}, sort_keys=False,
                               default_flow_style=None, width=100)
    return text


__all__ = [
    "CHECK_METRICS",
    "Check",
    "LOCALISATIONS",
    "PLOTS",
    "STEP_FIELDS",
    "Script",
    "ScriptedOperator",
    "Segment",
    "Step",
    "Timeline",
    "compile_timeline",
    "dump_script",
    "load_script",
    "loads_script",
    "parse_script",
    "resolve_mode",
    "shipped_scripts",
]
