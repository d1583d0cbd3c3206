"""Fuzzing (hypothesis): actions, configs and script files.

The contract under test (README "Errors"): every bad input raises a subclass of
:class:`~coopmanip.errors.CoopManipError` (a malformed action: ``InvalidAction``, and it changes
nothing), every good input runs, and no observation ever holds a NaN.

Regressions. The inputs that broke the contract when this file was first run (wrong-typed
actions, configs and env options, physically impossible sizes and rates, a script file that is
not UTF-8) are kept as explicit cases at the end of each section; the strategies generate their
classes of input too.

Runs derandomised (the same examples every run, so CI is reproducible). For a deeper search
set ``COOPMANIP_FUZZ_SCALE=10`` (ten times the examples, random seeds).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from coopmanip.controllers.arm_ik import IKConfig
from coopmanip.controllers.coupling import RateLimits
from coopmanip.controllers.formation import FormationGains
from coopmanip.controllers.grasp import GraspConfig
from coopmanip.envs.teleop_env import CoopManipEnv
from coopmanip.errors import CoopManipError, InvalidAction, ScriptError
from coopmanip.experiments.replay import make_env
from coopmanip.localisation import Dropout, TrackerConfig
from coopmanip.models.config import ObjectConfig, RobotConfig, SceneConfig, scene_preset
from coopmanip.policies.script import (
    STEP_FIELDS,
    ScriptedOperator,
    compile_timeline,
    load_script,
    loads_script,
)

_SCALE = int(os.environ.get("COOPMANIP_FUZZ_SCALE", "1"))


def _settings(n: int) -> settings:
    return settings(max_examples=n * _SCALE, deadline=None, derandomize=_SCALE == 1,
                    database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


#: how an episode may end (README "info"); 'physics diverged' is a NaN state and a failure
TERMINATIONS = ("fall:", "drop:", "tracking lost:", "force limit:")


def _finite_obs(env: CoopManipEnv, obs: dict) -> None:
    for k, v in obs.items():
        assert np.all(np.isfinite(np.asarray(v, dtype=float))), (k, v)
    assert env.observation_space.contains(obs), {k: v for k, v in obs.items()
                                                 if not env.observation_space[k].contains(v)}


def _check_info(info: dict) -> None:
    assert math.isfinite(info["internal_force"]), info["internal_force"]
    assert all(math.isfinite(v) for v in info["tracking_residual"].values()), info
    assert all(math.isfinite(e) for pair in info["formation_error"].values() for e in pair)
    assert all(math.isfinite(v) for v in info["reward_terms"].values())
    term = info["termination"]
    assert term == "" or term.startswith(TERMINATIONS), term


# ============================================================================== actions

_N = 2  # arms of the action-fuzz scene (fixed-pair)


@pytest.fixture(scope="module")
def fixed_pair():
    env = CoopManipEnv(scene="fixed-pair", base_fidelity="ideal")
    env.reset(seed=0)
    yield env
    env.close()


_nums = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                  st.floats(-1.0, 1.0), st.integers(-3, 3), st.integers(-10**30, 10**30))


def _arrays(elements: st.SearchStrategy, shapes: st.SearchStrategy) -> st.SearchStrategy:
    return shapes.flatmap(lambda shape: st.lists(elements, min_size=int(np.prod(shape)),
                                                 max_size=int(np.prod(shape))).map(
        lambda xs, shape=shape: np.array(xs, dtype=object).reshape(shape).tolist()
        if shape else xs[0]))


_shapes = st.one_of(st.just((6,)), st.just((2,)), st.just(()), st.tuples(st.integers(0, 8)),
                    st.tuples(st.integers(1, 3), st.integers(1, 6)))

_objects = st.one_of(st.builds(object), st.complex_numbers(), st.binary(max_size=3))
# mode: numbers of any kind (NaN, +-inf, bools), small arrays, text, objects
_mode_garbage = st.one_of(
    st.integers(-50, 50), st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(), st.none(), st.text(max_size=3), _objects,
    st.integers(0, 20).map(np.int64), st.floats(-2, 20).map(np.float64),
    st.lists(st.integers(0, 3), min_size=1, max_size=2).map(np.array))
# axes: any shape of numbers, NaN, inf, huge, out of range, None, text or object entries
_axes_garbage = st.one_of(
    _arrays(st.one_of(_nums, st.none()), _shapes),
    _arrays(st.one_of(_nums, st.text(max_size=2), _objects, st.booleans()), _shapes),
    _arrays(st.floats(-1.5, 1.5, width=32), st.just((6,))).map(
        lambda x: np.asarray(x, dtype=np.float32)),
    st.none(), st.text(max_size=6), _objects,
    st.dictionaries(st.sampled_from(["x", "y", "yaw"]), st.floats(-1, 1), max_size=2))
# grip: anything at all
_grip_garbage = st.one_of(
    _arrays(st.one_of(st.integers(-2, 3), st.floats(allow_nan=True), st.booleans(), st.none(),
                      st.text(max_size=2)), _shapes),
    st.text(max_size=4), st.none(), st.dictionaries(st.text(max_size=3), st.integers(0, 1)))

_valid_mode = st.integers(0, 2)  # fixed-pair: 3 modes (Equation 1, n=2, m=0)
_valid_axes = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(
    lambda x: np.asarray(x, dtype=np.float32))
_valid_grip = st.lists(st.integers(0, 1), min_size=_N, max_size=_N).map(
    lambda x: np.asarray(x, dtype=np.int8))


@st.composite
def _actions(draw):
    kind = draw(st.sampled_from(["valid", "field", "field", "keys", "type"]))
    a = {"mode": draw(_valid_mode), "axes": draw(_valid_axes), "grip": draw(_valid_grip)}
    if kind == "field":
        for f, garbage in (("mode", _mode_garbage), ("axes", _axes_garbage),
                           ("grip", _grip_garbage)):
            if draw(st.booleans()):
                a[f] = draw(garbage)
    elif kind == "keys":
        if draw(st.booleans()):
            del a[draw(st.sampled_from(sorted(a)))]
        else:
            a[draw(st.sampled_from(["extra", "Mode", "axis", 0]))] = 1
    elif kind == "type":
        return draw(st.one_of(st.none(), st.integers(), st.text(max_size=5),
                              st.lists(st.integers(), max_size=3),
                              st.tuples(_valid_mode, _valid_axes, _valid_grip)))
    return a


def _expected_valid(a: object, n_modes: int, n_arms: int) -> bool:
    """Our own reading of the action contract (README "Action")."""
    if not isinstance(a, dict) or set(a) != {"mode", "axes", "grip"}:
        return False
    m = a["mode"]
    # an integral real number; a bool is not a mode id
    if isinstance(m, (str, bytes, bool, complex)) or m is None or np.ndim(m) != 0:
        return False
    try:
        mv = float(m)
    except (TypeError, ValueError):
        return False
    if not (math.isfinite(mv) and mv == int(mv) and 0 <= mv < n_modes):
        return False

    def numbers(x: object) -> np.ndarray | None:  # real numbers (bools count), else None
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError):  # ragged nesting
            return None
        return arr.astype(float) if arr.dtype.kind in "biuf" else None

    axes = numbers(a["axes"])
    if axes is None or axes.shape != (6,) or not np.all(np.isfinite(axes)) \
            or np.any(np.abs(axes) > 1 + 1e-6):
        return False
    grip = numbers(a["grip"])
    return grip is not None and grip.shape == (n_arms,) and bool(
        np.all((grip == 0) | (grip == 1)))


@_settings(150)
@given(actions=st.lists(_actions(), min_size=1, max_size=4), seed=st.integers(0, 3))
def test_fuzzed_actions_either_step_or_raise_invalid_action_and_change_nothing(
        fixed_pair, actions, seed):
    env = fixed_pair
    obs, _ = env.reset(seed=seed)
    _finite_obs(env, obs)
    for a in actions:
        qpos, t = env.data.qpos.copy(), env.data.time
        valid = _expected_valid(a, len(env.modes), _N)
        try:
            obs, reward, terminated, truncated, info = env.step(a)
        except InvalidAction as exc:
            assert not valid, f"a valid action was refused: {a!r}: {exc}"
            # nothing moved: the bad action was refused before anything ran
            np.testing.assert_array_equal(env.data.qpos, qpos)
            assert env.data.time == t
            continue
        assert valid, f"a malformed action was accepted: {a!r}"
        _finite_obs(env, obs)
        _check_info(info)
        assert math.isfinite(reward)
        if terminated:
            break


# ----------------------------------------------------- valid command sequences, mobile scenes

@st.composite
def _command_sequences(draw, n_modes: int, n_arms: int, max_steps: int):
    out = []
    while sum(r for *_, r in out) < max_steps:
        mode = draw(st.integers(0, n_modes - 1))
        axes = np.asarray(draw(st.lists(st.sampled_from([-1.0, -0.5, 0.0, 0.0, 0.3, 1.0]),
                                        min_size=6, max_size=6)), np.float32)
        # grippers mostly closed: an open grip drops the object and ends the episode at once
        grip = np.asarray([draw(st.sampled_from([1, 1, 1, 0])) for _ in range(n_arms)], np.int8)
        out.append((mode, axes, grip, draw(st.integers(1, 8))))
    return out


_SEQ_SCENES = {  # scene, fidelity -> (examples, steps per example)
    ("paper-real", "gait"): (8, 30),
    ("paper-real", "ideal"): (8, 30),
    ("paper-sim", "gait"): (5, 30),
    ("trio", "ideal"): (5, 30),
}
_seq_envs: dict[tuple[str, str], CoopManipEnv] = {}


def _seq_env(scene: str, fidelity: str) -> CoopManipEnv:
    if (scene, fidelity) not in _seq_envs:
        _seq_envs[(scene, fidelity)] = CoopManipEnv(scene=scene, base_fidelity=fidelity)
    return _seq_envs[(scene, fidelity)]


@pytest.fixture(scope="module", autouse=True)
def _close_seq_envs():
    yield
    for env in _seq_envs.values():
        env.close()
    _seq_envs.clear()


@pytest.mark.parametrize("scene,fidelity", list(_SEQ_SCENES))
def test_random_valid_command_sequences_never_raise_and_never_give_nan(scene, fidelity):
    env = _seq_env(scene, fidelity)
    n_examples, max_steps = _SEQ_SCENES[(scene, fidelity)]
    n_arms = len(env.layout.robots)

    @_settings(n_examples)
    @given(seq=_command_sequences(len(env.modes), n_arms, max_steps), seed=st.integers(0, 99))
    def run(seq, seed):
        obs, _ = env.reset(seed=seed)
        _finite_obs(env, obs)
        for mode, axes, grip, repeat in seq:
            for _ in range(repeat):
                obs, reward, terminated, truncated, info = env.step(
                    {"mode": mode, "axes": axes, "grip": grip})
                _finite_obs(env, obs)
                _check_info(info)
                if terminated:
                    return

    run()


# ----------------------------------------------------- regressions (first found by this file)

@pytest.mark.parametrize("field,value", [
    pytest.param("mode", float("inf"), id="mode-inf-OverflowError"),
    pytest.param("axes", "abcdef", id="axes-str-ValueError"),
    pytest.param("axes", {"x": 1.0}, id="axes-dict-TypeError"),
    pytest.param("axes", [1j] * 6, id="axes-complex-TypeError"),
])
def test_an_action_field_of_a_wrong_type_raises_invalid_action(fixed_pair, field, value):
    a = {"mode": 0, "axes": np.zeros(6, np.float32), "grip": np.ones(_N, np.int8)}
    a[field] = value
    with pytest.raises(InvalidAction, match=field):
        fixed_pair.step(a)


# ============================================================================== configs

_real = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10),
                  st.floats(0, 2), st.integers(-5, 5), st.booleans())
_anything = st.one_of(_real, st.none(), st.text(max_size=4), st.lists(st.integers(), max_size=3),
                      st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))


def _fields(cls, overrides: dict[str, st.SearchStrategy]) -> st.SearchStrategy:
    """kwargs for ``cls``: each field left out, a plausible value, or ``overrides[field]``."""
    fields = dataclasses.fields(cls)
    required = [f.name for f in fields if f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING]
    return st.fixed_dictionaries({n: overrides.get(n, _anything) for n in required},
                                 optional={f.name: overrides.get(f.name, _anything)
                                           for f in fields if f.name not in required})


def _construct(cls, kw: dict):
    try:
        return cls(**kw)
    except CoopManipError as exc:
        assert str(exc), "an error must say what was wrong"
        return None


def _tuple_of(el: st.SearchStrategy, n: int) -> st.SearchStrategy:
    return st.one_of(st.tuples(*([el] * n)), st.lists(el, max_size=n + 1).map(tuple))


_vol_axis = st.one_of(st.tuples(_real, _real), st.tuples(st.floats(-3, 0), st.floats(0, 3)))
_CONFIGS = {
    # any value at all in any field
    "TrackerConfig": (TrackerConfig, {
        "volume": st.one_of(st.tuples(_vol_axis, _vol_axis, _vol_axis), _anything),
        "dropouts": st.one_of(st.lists(st.builds(Dropout, st.sampled_from(["r1/trunk", "x"]),
                                                 st.floats(0, 5), st.floats(0.1, 5)),
                                       max_size=2).map(tuple), _anything),
        "seed": st.one_of(st.integers(-3, 10**6), _anything)}),
    "Dropout": (Dropout, {"body": st.one_of(st.sampled_from(["r1/trunk", ""]), _anything)}),
    "IKConfig": (IKConfig, {"iterations": st.one_of(st.integers(-2, 60), _anything),
                            "solver": st.one_of(st.sampled_from(["daqp", "osqp", "nope"]),
                                                _anything),
                            "collision": st.one_of(st.booleans(), _anything)}),
    "FormationGains": (FormationGains, {"holonomic": st.one_of(st.booleans(), _anything)}),
    "RateLimits": (RateLimits, {}),
    "GraspConfig": (GraspConfig, {}),
    "ObjectConfig": (ObjectConfig, {"shape": st.one_of(st.sampled_from(["bar", "disc", "cube"]),
                                                       _anything)}),
    "RobotConfig": (RobotConfig, {
        "name": st.one_of(st.sampled_from(["r1", "", "a/b", "r 2"]), _anything),
        "base": st.one_of(st.sampled_from(["a1", "aliengo", "husky", "dingo_o", "pedestal"]),
                          _anything),
        "arm": st.one_of(st.sampled_from(["coop6", "vx300s", "gen3"]), _anything),
        "pos": st.one_of(_tuple_of(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                             st.integers(), st.floats(-3, 3)), 2), _anything),
        "yaw": _anything}),
}


@pytest.mark.parametrize("name", list(_CONFIGS))
def test_fuzzed_config_fields_construct_or_raise_a_typed_error(name):
    cls, overrides = _CONFIGS[name]

    @_settings(150)
    @given(kw=_fields(cls, overrides))
    def run(kw):
        cfg = _construct(cls, kw)
        if cfg is not None:  # accepted: it must be an equal, hashable, frozen value
            assert cfg == dataclasses.replace(cfg)
            with pytest.raises(dataclasses.FrozenInstanceError):
                setattr(cfg, dataclasses.fields(cls)[0].name, None)

    run()


_robot = st.builds(RobotConfig, name=st.sampled_from(["r1", "r2", "r3"]),
                   base=st.sampled_from(["a1", "pedestal", "husky"]),
                   arm=st.sampled_from(["coop6", "vx300s"]),
                   pos=st.tuples(st.floats(-2, 2), st.floats(-2, 2)), yaw=st.floats(-4, 4))


@_settings(150)
@given(kw=st.fixed_dictionaries(
    {"robots": st.one_of(st.lists(_robot, max_size=8).map(tuple), st.lists(_robot, max_size=3),
                         st.lists(st.one_of(_robot, _anything), max_size=3).map(tuple),
                         _anything)},
    optional={"object": st.one_of(st.builds(ObjectConfig, shape=st.sampled_from(["bar", "disc"])),
                                  _anything),
              "start": st.one_of(st.sampled_from(["grasped", "free", "held"]), _anything),
              "base_fidelity": st.one_of(st.sampled_from(["gait", "ideal", "fast"]), _anything),
              "timestep": st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                    st.floats(0, 0.02), _anything),
              "name": st.one_of(st.text(max_size=5), _anything)}))
def test_fuzzed_scene_configs_construct_or_raise_a_typed_error(kw):
    _construct(SceneConfig, kw)


# ----------------------------------------------------- valid configs run without NaN

_pos = st.floats(1e-3, 1e3)
_valid_controller_configs = st.fixed_dictionaries({}, optional={
    "grasp": st.builds(GraspConfig, max_distance=st.floats(1e-3, 0.2),
                       max_angle_deg=st.floats(1, 90), force_limit=_pos, torque_limit=_pos,
                       slip_after_s=st.floats(0, 1)),
    "ik": st.builds(IKConfig, position_cost=st.floats(0, 100), orientation_cost=st.floats(0, 100),
                    posture_cost=st.floats(0, 1), lm_damping=st.floats(0, 10),
                    damping=st.floats(0, 1), iterations=st.integers(1, 4),
                    max_joint_speed=st.floats(0, 10), collision=st.booleans()),
    "formation": st.builds(FormationGains, kp_lin=st.floats(0, 10), ki_lin=st.floats(0, 5),
                           kd_lin=st.floats(0, 1), kp_yaw=st.floats(0, 10),
                           ki_yaw=st.floats(0, 5), max_correction_lin=st.floats(0.01, 1)),
    # rates up to the env's MAX_RATE (5 m/s or rad/s); above it: ConfigError (regression below)
    "rate_limits": st.builds(RateLimits, *[st.floats(0, 5)] * 6),
    "localisation": st.one_of(st.sampled_from(["optitrack", "ground-truth"]), st.builds(
        TrackerConfig, rate_hz=st.floats(30, 500), latency_s=st.floats(0, 0.05),
        pos_noise_m=st.floats(0, 0.01), rot_noise_deg=st.floats(0, 2),
        max_loss_s=st.floats(0.05, 5),
        dropouts=st.lists(st.builds(Dropout, st.sampled_from(["r1/trunk", "r2/trunk"]),
                                    st.floats(0.05, 0.5), st.floats(0.05, 1)),
                          max_size=2).map(tuple))),
})


@_settings(12)
@given(kw=_valid_controller_configs, fidelity=st.sampled_from(["ideal", "gait"]),
       axes=st.lists(st.sampled_from([-1.0, 0.0, 0.5, 1.0]), min_size=6, max_size=6))
def test_any_valid_controller_config_runs_without_nan(kw, fidelity, axes):
    # dropouts start after the first frame: a base unseen at reset raises (test_faults.py)
    env = CoopManipEnv(scene="paper-real", base_fidelity=fidelity, **kw)
    try:
        obs, _ = env.reset(seed=0)
        group5 = next(m.id for m in env.modes if m.group == 5)
        for _ in range(12):
            obs, _, terminated, _, info = env.step(
                {"mode": group5, "axes": np.asarray(axes, np.float32),
                 "grip": np.ones(2, np.int8)})
            _finite_obs(env, obs)
            _check_info(info)
            if terminated:
                break
    finally:
        env.close()


def _object_or_none(**kw) -> ObjectConfig | None:
    try:
        return ObjectConfig(**kw)
    except CoopManipError:  # e.g. grasp_inset >= length / 2
        return None


@_settings(12)
@given(obj=st.builds(_object_or_none, shape=st.just("bar"), length=st.floats(0.1, 3.0),
                     width=st.floats(0.01, 0.07), height=st.floats(0.01, 0.3),
                     mass=st.floats(1e-3, 20.0), stand_height=st.floats(0.01, 2.0),
                     friction=st.floats(1e-3, 5.0), grasp_inset=st.floats(0.0, 0.2)),
       start=st.sampled_from(["grasped", "free"]))
def test_any_valid_object_builds_a_scene_or_says_why_and_runs_without_nan(obj, start):
    # every size ObjectConfig accepts (its documented bounds), not only the sensible ones
    assume(obj is not None)
    cfg = dataclasses.replace(scene_preset("fixed-pair"), object=obj, start=start)
    try:
        env = CoopManipEnv(scene=cfg, base_fidelity="ideal")
    except CoopManipError as exc:  # e.g. a grasp site the arms cannot reach: says so
        assert "reach" in str(exc) or "ObjectConfig" in str(exc), exc
        return
    try:
        obs, _ = env.reset(seed=0)
        _finite_obs(env, obs)
        group4 = next(m.id for m in env.modes if m.group == 4)
        for k in range(10):
            axes = np.zeros(6, np.float32)
            axes[2 if k < 5 else 3] = 0.5
            obs, _, terminated, _, info = env.step(
                {"mode": group4, "axes": axes, "grip": np.full(2, start == "grasped", np.int8)})
            _finite_obs(env, obs)
            _check_info(info)
            if terminated:
                break
    finally:
        env.close()


# ----------------------------------------------------- regressions (first found by this file)

_r1 = RobotConfig("r1", "pedestal", "vx300s", pos=(-0.82, 0.0))
_r2 = RobotConfig("r2", "pedestal", "vx300s", pos=(0.82, 0.0), yaw=math.pi)


@pytest.mark.parametrize("build", [
    pytest.param(lambda: SceneConfig((1, 2)), id="SceneConfig-robots-not-RobotConfig"),
    pytest.param(lambda: SceneConfig(None), id="SceneConfig-robots-None"),
    pytest.param(lambda: SceneConfig((_r1, _r2), object="bar"), id="SceneConfig-object-str"),
    pytest.param(lambda: SceneConfig((_r1, _r2), timestep="0.002"), id="SceneConfig-timestep-str"),
    pytest.param(lambda: RobotConfig(3), id="RobotConfig-name-int"),
    pytest.param(lambda: RobotConfig("r1", pos="ab"), id="RobotConfig-pos-str"),
    pytest.param(lambda: RobotConfig("r1", pos=None), id="RobotConfig-pos-None"),
    pytest.param(lambda: RobotConfig("r1", yaw="x"), id="RobotConfig-yaw-str"),
    pytest.param(lambda: RobotConfig("r1", base=["a1"]), id="RobotConfig-base-list"),
    pytest.param(lambda: RobotConfig("r1", custom="x"), id="RobotConfig-custom-str"),
    pytest.param(lambda: ObjectConfig(grasp_inset="x"), id="ObjectConfig-grasp_inset-str"),
    pytest.param(lambda: GraspConfig(slip_after_s=None), id="GraspConfig-slip_after_s-None"),
    pytest.param(lambda: GraspConfig(force_limit=True), id="GraspConfig-force_limit-bool"),
    pytest.param(lambda: ObjectConfig(mass=True), id="ObjectConfig-mass-bool"),
])
def test_a_config_field_of_a_wrong_type_raises_config_error(build):
    with pytest.raises(CoopManipError):
        build()


def _build_env(**kw):
    env = CoopManipEnv(**kw)
    env.reset(seed=0)
    env.step({"mode": 0, "axes": np.zeros(6, np.float32), "grip": np.ones(2, np.int8)})


@pytest.mark.parametrize("kw", [
    pytest.param({"ik": "x"}, id="ik-str"),
    pytest.param({"grasp": 3}, id="grasp-int"),
    pytest.param({"limits": 3}, id="limits-int"),
    pytest.param({"servo": 3}, id="servo-int"),
    pytest.param({"formation": "x"}, id="formation-str"),
    pytest.param({"task": "carry", "task_params": 3}, id="task_params-int"),
    pytest.param({"max_episode_seconds": -1.0}, id="max_episode_seconds-negative"),
    pytest.param({"max_episode_seconds": float("nan")}, id="max_episode_seconds-nan"),
    pytest.param({"rate_limits": RateLimits(*(1e300,) * 6)}, id="rate_limits-1e300"),
    pytest.param({"object": {"width": 1e-9}}, id="object-width-1e-9"),
    pytest.param({"object": {"height": 100.0}}, id="object-height-100"),
])
def test_env_options_of_a_wrong_type_or_size_raise_config_error(kw):
    # the contract: a ConfigError at construction, naming the option (not an AttributeError
    # mid-step, a MuJoCo ValueError, or a silent MuJoCo reset of the simulation)
    from coopmanip.errors import ConfigError

    with pytest.raises(ConfigError):
        obj = kw.pop("object", None)
        scene = (dataclasses.replace(scene_preset("fixed-pair"), object=ObjectConfig(**obj))
                 if obj is not None else "fixed-pair")
        _build_env(scene=scene, base_fidelity="ideal", **kw)


# ============================================================================== scripts

_FP_LABELS = ["1 arm r1", "1 arm r2", "4 bimanual r1+r2"]  # fixed-pair's modes
_tick = st.integers(0, 30).map(lambda k: round(k * 0.05, 2))
_step_values = {
    "time": st.one_of(_tick, _anything),
    "duration": st.one_of(_tick.filter(lambda t: t > 0), st.floats(-1, 2), _anything),
    "mode": st.one_of(st.sampled_from(_FP_LABELS + ["nope"]),
                      st.tuples(st.integers(0, 7), st.integers(-1, 3)).map(list), _anything),
    "axes": st.one_of(st.dictionaries(st.sampled_from(["x", "y", "z", "roll", "pitch", "yaw",
                                                       "w"]), st.floats(-1.5, 1.5), max_size=3),
                      st.lists(st.floats(-1.2, 1.2), min_size=5, max_size=7), _anything),
    "grip": st.one_of(st.dictionaries(st.sampled_from(["r1", "r2", "r3"]),
                                      st.sampled_from([0, 1, True, "open", "close", 2]),
                                      max_size=2),
                      st.lists(st.sampled_from([0, 1, "closed"]), max_size=3), _anything),
    "label": st.one_of(st.text(max_size=6), _anything),
}
_step = st.fixed_dictionaries({}, optional={**_step_values,
                                            "bogus": _anything})
_top = {
    "name": st.one_of(st.sampled_from(["fz", "a b", "x/y", ""]), _anything),
    "description": st.one_of(st.text(max_size=10), _anything),
    "scene": st.one_of(st.just("fixed-pair"), st.sampled_from(["paper-real", "nope"]), _anything),
    "base_fidelity": st.one_of(st.sampled_from(["ideal", "gait", "x"]), _anything),
    "localisation": st.one_of(st.sampled_from(["optitrack", "ground-truth", "gps"]), _anything),
    "start": st.one_of(st.sampled_from(["grasped", "free", "x"]), _anything),
    "seed": st.one_of(st.integers(-1, 5), _anything),
    "control_hz": st.one_of(st.sampled_from([20, 25, 10, 33, 0]), _anything),
    "rate_limits": st.one_of(st.dictionaries(st.sampled_from(["ee_linear", "base_vx", "nope"]),
                                             st.floats(-1, 1), max_size=2), _anything),
    "initial_mode": st.one_of(st.sampled_from(_FP_LABELS), _anything),
    "end": st.one_of(st.floats(0, 2), _anything),
    "steps": st.one_of(st.lists(_step, min_size=1, max_size=4), _anything),
    "checks": st.one_of(st.lists(st.fixed_dictionaries(
        {"max": st.dictionaries(st.sampled_from(["ee_tracking_rms_mm", "drops", "speed"]),
                                st.floats(-1, 10), max_size=2)},
        optional={"where": st.one_of(st.just("all"), st.dictionaries(
            st.sampled_from(["groups", "labels", "from", "until", "when"]), _anything,
            max_size=2))}), max_size=2), _anything),
    "plot": st.one_of(st.sampled_from(["sequence", "circle", "pie"]), _anything),
    "bogus": _anything,
}
_documents = st.one_of(
    st.fixed_dictionaries({"name": st.just("fz"), "scene": st.just("fixed-pair"),
                           "steps": st.lists(_step, min_size=1, max_size=4)},
                          optional={k: v for k, v in _top.items()
                                    if k not in ("name", "scene", "steps")}),
    st.fixed_dictionaries({}, optional=_top),
    _anything)


def _load_or_error(text: str):
    try:
        script = loads_script(text, "<fuzz>", "fz")
        return script, compile_timeline(script)
    except ScriptError as exc:
        assert str(exc).startswith("<fuzz>") or "step" in str(exc) or "field" in str(exc), exc
        return None, None


@_settings(300)
@given(doc=_documents)
def test_fuzzed_script_documents_parse_or_raise_script_error(doc):
    text = yaml.safe_dump(doc, allow_unicode=True)
    _load_or_error(text)


@_settings(200)
@given(text=st.one_of(st.text(max_size=80),
                      st.text(alphabet=":-[]{},#&*!|>'\"%@` \n\tabc01", max_size=60)))
def test_fuzzed_script_text_parses_or_raises_script_error(text):
    _load_or_error(text)


@_settings(50)
@given(data=st.one_of(st.text(max_size=60).map(lambda s: s.encode("utf-8")),
                      st.text(max_size=60).map(lambda s: s.encode("utf-16")),
                      st.binary(max_size=60),
                      st.sampled_from([b"", b"name: x\n", b"\xef\xbb\xbfname: x\n"])))
def test_fuzzed_script_files_load_or_raise_script_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("scripts") / "fuzzed.yaml"
    path.write_bytes(data)
    try:
        load_script(path)
    except ScriptError as exc:
        assert str(exc)


def test_missing_files_and_folders_raise_script_error(tmp_path):
    for p in (tmp_path / "absent.yaml", tmp_path, Path("no/such/dir/x.yaml")):
        with pytest.raises(ScriptError, match="shipped scripts"):
            load_script(p)


def test_a_script_file_that_is_not_utf8_raises_script_error(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"name: caf\xe9\nscene: fixed-pair\nsteps: [{duration: 1}]\n")
    with pytest.raises(ScriptError):
        load_script(path)


_valid_step = st.fixed_dictionaries(
    {"duration": st.integers(1, 6).map(lambda k: round(k * 0.05, 2))},
    optional={"mode": st.sampled_from(_FP_LABELS),
              "axes": st.dictionaries(st.sampled_from(["x", "y", "z", "roll", "yaw"]),
                                      st.sampled_from([-1.0, -0.5, 0.5, 1.0]), max_size=2),
              "grip": st.fixed_dictionaries({"r1": st.sampled_from([0, 1, 1]),
                                             "r2": st.sampled_from([0, 1, 1])})})


@_settings(8)
@given(steps=st.lists(_valid_step, min_size=1, max_size=5),
       opts=st.fixed_dictionaries({}, optional={
           "start": st.sampled_from(["grasped", "free"]),
           "localisation": st.sampled_from(["optitrack", "ground-truth"]),
           "control_hz": st.sampled_from([20, 25, 50])}))
def test_a_compiled_script_plays_without_raising_or_nan(steps, opts):
    # durations are multiples of 1/20 s; at 25 or 50 Hz some are not multiples of the period
    text = yaml.safe_dump({"name": "fz", "scene": "fixed-pair", "base_fidelity": "ideal",
                           "steps": steps, **opts})
    script, timeline = _load_or_error(text)
    assume(timeline is not None)
    env = make_env(script)
    try:
        obs, _ = env.reset(seed=script.seed, options={"mode": timeline.initial_mode})
        operator = ScriptedOperator(timeline)
        for _ in range(min(len(operator), 60)):
            obs, _, terminated, _, info = env.step(operator.act(obs).action)
            _finite_obs(env, obs)
            _check_info(info)
            if terminated:
                break
    finally:
        env.close()


def test_step_fields_are_the_ones_fuzzed():
    # keeps the strategies above in step with the format
    assert set(_step_values) == set(STEP_FIELDS)
