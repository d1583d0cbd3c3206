"""coopmanip.validate: the one field check of the configs, and the configs that use it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopmanip.controllers.arm_servo import ServoConfig
from coopmanip.controllers.formation import FormationGains
from coopmanip.controllers.grasp import GraspConfig
from coopmanip.envs.tasks import CarryParams
from coopmanip.errors import ConfigError
from coopmanip.localisation import Dropout, TrackerConfig
from coopmanip.models.config import ObjectConfig, RobotConfig, SceneConfig
from coopmanip.policies.agents import PolicySpec
from coopmanip.policies.devices import load_gamepad_mapping, load_keyboard_mapping
from coopmanip.validate import allowed, check_bool, check_int, check_interval, check_real


def test_the_message_names_the_field_the_value_and_the_range():
    with pytest.raises(ConfigError) as e:
        check_real("Thing", "rate_hz", 0.0, 0.0, 2000.0, lo_open=True, unit="[Hz]")
    assert str(e.value) == ("Thing.rate_hz = 0.0 is out of range; allowed: "
                            "0 < rate_hz <= 2000 [Hz]")
    with pytest.raises(ConfigError, match=r"^Thing\.x = True is not a real number; allowed: "
                                          r"x > 0 \[N\]$"):
        check_real("Thing", "x", True, 0.0, lo_open=True, unit="[N]")
    with pytest.raises(ConfigError, match=r"^Thing\.x = nan is not finite; allowed: "
                                          r"a finite number$"):
        check_real("Thing", "x", math.nan)
    with pytest.raises(ConfigError, match=r"'fast' is not a real number; allowed: x < 1$"):
        check_real("Thing", "x", "fast", hi=1.0, hi_open=True)


def test_allowed_words_every_kind_of_bound():
    assert allowed("a") == "a finite number"
    assert allowed("a", 0.0) == "a >= 0"
    assert allowed("a", 0.0, lo_open=True, unit="[m]") == "a > 0 [m]"
    assert allowed("a", hi=3.0, hi_open=True) == "a < 3"
    assert allowed("a", -1.0, 0.5, hi_open=True) == "-1 <= a < 0.5"


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10), st.floats(-10, 10),
       st.booleans(), st.booleans())
def test_check_real_accepts_exactly_the_finite_values_in_range(v, lo, hi, lo_open, hi_open):
    inside = (math.isfinite(v) and (v > lo if lo_open else v >= lo)
              and (v < hi if hi_open else v <= hi))
    if inside:
        assert check_real("T", "v", v, lo, hi, lo_open=lo_open, hi_open=hi_open) == v
    else:
        with pytest.raises(ConfigError, match=r"T\.v = "):
            check_real("T", "v", v, lo, hi, lo_open=lo_open, hi_open=hi_open)


def test_numpy_numbers_are_numbers_and_bools_are_not():
    assert check_real("T", "v", np.float32(0.5), 0.0, 1.0) == 0.5
    assert type(check_real("T", "v", np.int64(1))) is float
    for b in (True, np.True_):
        with pytest.raises(ConfigError, match="not a real number"):
            check_real("T", "v", b)
        with pytest.raises(ConfigError, match="not an integer"):
            check_int("T", "n", b)
    assert check_int("T", "n", np.int64(3), 1) == 3
    with pytest.raises(ConfigError, match=r"^T\.n = 1\.5 is not an integer; allowed: n >= 0$"):
        check_int("T", "n", 1.5, 0)
    with pytest.raises(ConfigError, match=r"^T\.n = 51 is out of range; allowed: 1 <= n <= 50$"):
        check_int("T", "n", 51, 1, 50)


def test_check_bool_and_check_interval():
    assert check_bool("T", "b", False) is False
    with pytest.raises(ConfigError, match=r"T\.b must be True or False, got 1"):
        check_bool("T", "b", 1)
    assert check_interval("T", "r", (1, 2.5), 0.0) == (1.0, 2.5)
    with pytest.raises(ConfigError, match=r"T\.r = \(2\.0, 1\.0\) has min > max; allowed: "
                                          r"\(min, max\) with 0 <= min <= max \[m\]"):
        check_interval("T", "r", (2.0, 1.0), 0.0, unit="[m]")
    with pytest.raises(ConfigError, match=r"T\.r\[0\] = -1\.0 is out of range"):
        check_interval("T", "r", (-1.0, 1.0), 0.0)
    with pytest.raises(ConfigError, match=r"T\.r = 3 is not a pair"):
        check_interval("T", "r", 3)


_GAMEPAD = load_gamepad_mapping()
_KEYBOARD = load_keyboard_mapping()
_SPEC = dict(task="carry", action="object", mode="m", n_robots=2, n_modes=3, leader=0)


@pytest.mark.parametrize(("make", "owner", "field", "value", "words"), [
    (lambda v: TrackerConfig(rate_hz=v), "TrackerConfig", "rate_hz", 0.0, "0 < rate_hz <= 2000"),
    (lambda v: TrackerConfig(seed=v), "TrackerConfig", "seed", -1, "seed >= 0"),
    (lambda v: Dropout("a", 0.0, v), "Dropout", "duration_s", 0.0, "0 < duration_s"),
    (lambda v: GraspConfig(force_limit=v), "GraspConfig", "force_limit", True,
     "force_limit > 0 [N]"),
    (lambda v: GraspConfig(slip_after_s=v), "GraspConfig", "slip_after_s", -0.1,
     "slip_after_s >= 0 [s]"),
    (lambda v: ServoConfig(ki=v), "ServoConfig", "ki", math.inf, "ki >= 0 [1/s]"),
    (lambda v: FormationGains(max_correction_lin=v), "FormationGains", "max_correction_lin",
     0.0, "0 < max_correction_lin <= 10 [m/s]"),
    (lambda v: ObjectConfig(mass=v), "ObjectConfig", "mass", -1.0, "0.001 <= mass <= 20 [kg]"),
    (lambda v: ObjectConfig(grasp_inset=v), "ObjectConfig", "grasp_inset", 0.5,
     "0 <= grasp_inset < 0.4 [m]"),
    (lambda v: RobotConfig("r1", pos=(0.0, v)), "RobotConfig", "pos[1]", 1e3,
     "-100 <= pos[1] <= 100 [m]"),
    (lambda v: SceneConfig((RobotConfig("r1"),), timestep=v), "SceneConfig", "timestep", 0.02,
     "0 < timestep <= 0.01 [s]"),
    (lambda v: CarryParams(goal_distance=(v, 2.0)), "CarryParams", "goal_distance[0]", -1.0,
     "goal_distance[0] >= 0 [m]"),
    (lambda v: PolicySpec(**{**_SPEC, "n_robots": v}), "PolicySpec", "n_robots", 0,
     "n_robots >= 1"),
    (lambda v: PolicySpec(**_SPEC, base_limits=(0.3, v, 0.4)), "PolicySpec", "base_limits[1]",
     -0.1, "base_limits[1] > 0"),
    (lambda v: dataclasses.replace(_GAMEPAD, deadzone=v), "GamepadMapping", "deadzone", 1.0,
     "0 <= deadzone < 1"),
    (lambda v: dataclasses.replace(_KEYBOARD, step=v), "KeyboardMapping", "step", 0.0,
     "0 < step <= 1"),
])
def test_every_config_reports_a_bad_field_the_same_way(make, owner, field, value, words):
    with pytest.raises(ConfigError) as e:
        make(value)
    msg = str(e.value)
    assert msg.startswith(f"{owner}.{field} = {value!r} is "), msg
    assert msg.endswith(words) or f"allowed: {words}" in msg, msg
